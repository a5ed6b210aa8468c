//! A configuration built in layers, each key remembering the layer that last set it.
//!
//! ```
//! # #[derive(Debug, Default, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
//! # #[serde(default, deny_unknown_fields)]
//! # struct Config { iterations: usize, weight: f32 }
//! let mut c = stage::Layered::new(Config { iterations: 100, weight: 0.5 });
//! c.overlay("preset object", "iterations = 200").unwrap();
//! c.change("--iters", |c| c.iterations = 50);
//! assert_eq!(c.config.iterations, 50);
//! assert_eq!(c.origin("iterations"), "--iters");
//! assert_eq!(c.origin("weight"), "default");
//! assert!(c.annotated_toml().contains("weight = 0.5  # default"));
//! ```

use serde::de::DeserializeOwned;
use serde::Serialize;
use std::collections::BTreeMap;

/// A configuration and, per dotted key (`depth.weight`), the layer that last set it.
#[derive(Debug, Clone, PartialEq)]
pub struct Layered<T> {
    pub config: T,
    origins: BTreeMap<String, String>,
}

impl<T: Serialize + DeserializeOwned + Clone> Layered<T> {
    /// The defaults: every key's origin is "default".
    pub fn new(defaults: T) -> Self {
        Layered { config: defaults, origins: BTreeMap::new() }
    }

    /// The layer that last set `key` (dotted), "default" when none did.
    pub fn origin(&self, key: &str) -> &str {
        self.origins.get(key).map(String::as_str).unwrap_or("default")
    }

    /// Keys set by a layer other than the defaults, with their layer.
    pub fn origins(&self) -> &BTreeMap<String, String> {
        &self.origins
    }

    /// Applies the keys of the TOML text `text` (a partial configuration) as layer `name`.
    /// Unknown keys and values of the wrong type are errors naming the layer.
    pub fn overlay(&mut self, name: &str, text: &str) -> Result<(), String> {
        let table: toml::Table = toml::from_str(text).map_err(|e| format!("{name}: {e}"))?;
        self.overlay_table(name, table)
    }

    /// [`Self::overlay`] with a parsed table.
    pub fn overlay_table(&mut self, name: &str, table: toml::Table) -> Result<(), String> {
        let mut current = to_table(&self.config);
        let mut keys = Vec::new();
        merge(&mut current, table, "", &mut keys);
        self.config = toml::Value::Table(current).try_into().map_err(|e: toml::de::Error| format!("{name}: {e}"))?;
        for k in keys {
            self.origins.insert(k, name.to_string());
        }
        Ok(())
    }

    /// Applies a change made in code (a flag, the quality, the survey) as layer `name`: the
    /// keys whose values it changes are recorded as set by it.
    pub fn change(&mut self, name: &str, f: impl FnOnce(&mut T)) {
        let before = flatten(&to_table(&self.config));
        f(&mut self.config);
        let after = flatten(&to_table(&self.config));
        for (k, v) in after {
            if before.get(&k) != Some(&v) {
                self.origins.insert(k, name.to_string());
            }
        }
    }

    /// The configuration as TOML with each key's origin as a comment on its line.
    pub fn annotated_toml(&self) -> String {
        let text = toml::to_string(&self.config).unwrap_or_default();
        let mut section = String::new();
        let mut out = String::with_capacity(text.len() * 2);
        for line in text.lines() {
            let trimmed = line.trim();
            if trimmed.starts_with('[') && trimmed.ends_with(']') {
                section = trimmed.trim_matches(|c| c == '[' || c == ']').to_string();
                out.push_str(line);
            } else if let Some((key, _)) = line.split_once(" = ") {
                let dotted =
                    if section.is_empty() { key.trim().to_string() } else { format!("{section}.{}", key.trim()) };
                out.push_str(&format!("{line}  # {}", self.origin(&dotted)));
            } else {
                out.push_str(line);
            }
            out.push('\n');
        }
        out
    }
}

impl<T: Serialize + DeserializeOwned + Clone> From<T> for Layered<T> {
    /// A configuration with no layers recorded (every key reads as "default").
    fn from(config: T) -> Self {
        Layered::new(config)
    }
}

/// A configuration file's text as a table, with its `base` key (the preset it is an overlay
/// on) taken out.
pub fn split_base(text: &str, what: &str) -> Result<(Option<String>, toml::Table), String> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut table: toml::Table = toml::from_str(text).map_err(|e| format!("{what}: {e}"))?;
    match table.remove("base") {
        None => Ok((None, table)),
        Some(toml::Value::String(b)) => Ok((Some(b), table)),
        Some(v) => Err(format!("{what}: base names a preset (a string such as \"indoor\"), got {v}")),
    }
}

fn to_table<T: Serialize>(c: &T) -> toml::Table {
    toml::Table::try_from(c).unwrap_or_default()
}

/// Merges `over` into `base` key by key (tables recursively), listing the dotted keys set.
fn merge(base: &mut toml::Table, over: toml::Table, prefix: &str, keys: &mut Vec<String>) {
    for (k, v) in over {
        let dotted = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o, &dotted, keys),
            (_, v) => {
                if let toml::Value::Table(t) = &v {
                    keys.extend(flatten(t).into_keys().map(|s| format!("{dotted}.{s}")));
                } else {
                    keys.push(dotted);
                }
                base.insert(k, v);
            }
        }
    }
}

/// Dotted key → value of every leaf of `t`.
fn flatten(t: &toml::Table) -> BTreeMap<String, toml::Value> {
    let mut out = BTreeMap::new();
    for (k, v) in t {
        match v {
            toml::Value::Table(sub) => {
                for (sk, sv) in flatten(sub) {
                    out.insert(format!("{k}.{sk}"), sv);
                }
            }
            v => {
                out.insert(k.clone(), v.clone());
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Inner {
        enabled: bool,
        weight: f32,
    }

    #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Config {
        iterations: usize,
        schedule: Vec<f64>,
        depth: Inner,
    }

    impl Default for Inner {
        fn default() -> Self {
            Inner { enabled: false, weight: 0.5 }
        }
    }

    impl Default for Config {
        fn default() -> Self {
            Config { iterations: 100, schedule: vec![0.25, 0.5], depth: Inner::default() }
        }
    }

    #[test]
    fn layers_set_keys_and_remember_which_did() {
        let mut c = Layered::new(Config::default());
        c.overlay("preset object", "iterations = 300\n[depth]\nweight = 2.0").unwrap();
        c.overlay("file user.toml", "[depth]\nenabled = true").unwrap();
        c.change("--quality best", |c| c.iterations *= 2);
        c.change("a change that changes nothing", |c| c.depth.weight = 2.0);
        assert_eq!(c.config.iterations, 600);
        assert_eq!(c.config.depth, Inner { enabled: true, weight: 2.0 });
        assert_eq!(c.origin("iterations"), "--quality best");
        assert_eq!(c.origin("depth.weight"), "preset object");
        assert_eq!(c.origin("depth.enabled"), "file user.toml");
        assert_eq!(c.origin("schedule"), "default");
        let text = c.annotated_toml();
        assert!(text.contains("iterations = 600  # --quality best"), "{text}");
        assert!(text.contains("enabled = true  # file user.toml"), "{text}");
        // The annotated text is the configuration again.
        let back: Config = toml::from_str(&text).unwrap();
        assert_eq!(back, c.config);
    }

    #[test]
    fn a_bad_layer_is_refused_by_name_and_changes_nothing() {
        let mut c = Layered::new(Config::default());
        let e = c.overlay("file bad.toml", "iteration = 3").unwrap_err();
        assert!(e.contains("bad.toml") && e.contains("iteration"), "{e}");
        let e = c.overlay("file bad.toml", "[depth]\nweight = \"heavy\"").unwrap_err();
        assert!(e.contains("bad.toml"), "{e}");
        assert_eq!(c.config, Config::default());
        assert!(c.origins().is_empty());
    }
}
