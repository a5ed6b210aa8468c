//! The page itself: sections appended in order, then closed by [`Page::finish`].

use std::fmt::Write;

/// Escapes text for HTML element content and attribute values.
pub fn escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            _ => o.push(c),
        }
    }
    o
}

/// Human labels (with units) of the keys the stages write; others show as their key.
fn label(key: &str) -> Option<&'static str> {
    Some(match key {
        "heldout_psnr" => "held-out PSNR (dB)",
        "heldout_ssim" => "held-out SSIM",
        "heldout_views" => "held-out views",
        "heldout_bin" => "held-out views seen at 1/n of their size",
        "final_train_psnr" => "final training PSNR (dB)",
        "depth_median_abs_error" => "depth median |error| (world units)",
        "depth_median_abs_error_rel_diagonal" => "depth median |error| / scene diagonal",
        "depth_median_abs_error_textured" => "depth median |error|, textured pixels (world units)",
        "depth_median_signed_error" => "depth median error, rendered − true (world units)",
        "depth_median_abs_error_plain" => "depth median |error|, plain pixels (world units)",
        "iterations" => "iterations",
        "train_seconds" => "training time (s)",
        "rays_per_s" => "rays / s",
        "samples_per_s" => "samples / s",
        "resolution" => "grid resolution",
        "mesh_faces" => "mesh faces",
        "mesh_vertices" => "mesh vertices",
        "with_prior" => "trained with the prior",
        "accuracy" => "accuracy (mean distance, world units)",
        "completeness" => "completeness (mean distance, world units)",
        "chamfer" => "Chamfer distance",
        "precision" => "precision (5 cm)",
        "recall" => "recall (5 cm)",
        "fscore" => "F-score (5 cm)",
        "fscore_2cm" => "F-score (2 cm)",
        "normal_consistency" => "normal consistency",
        "objects_accuracy" => "objects: accuracy",
        "objects_completeness" => "objects: completeness",
        "objects_precision" => "objects: precision (5 cm)",
        "objects_recall" => "objects: recall (5 cm)",
        "objects_fscore" => "objects: F-score (5 cm)",
        "objects_fscore_2cm" => "objects: F-score (2 cm)",
        "structure_rms" => "walls, floor, ceiling: RMS distance (world units)",
        "structure_offset" => "walls, floor, ceiling: mean offset in front of the truth (world units)",
        "faces_gt" => "ground-truth faces evaluated",
        "faces_pred" => "predicted faces evaluated",
        "rays" => "training rays asked",
        "coverage" => "fraction stopped inside the box",
        "rise" => "opacity 0.1 → 0.9 over (fraction of the box diagonal, median)",
        "opaque" => "fraction reaching opacity 0.9",
        "at_faces" => "of those stopped, fraction at the box face they leave by",
        _ => return None,
    })
}

fn format_value(v: &serde_json::Value) -> String {
    match v {
        serde_json::Value::Number(n) => match (n.as_i64(), n.as_f64()) {
            (Some(i), _) => i.to_string(),
            (None, Some(f)) if f.abs() >= 1000.0 => format!("{f:.0}"),
            (None, Some(f)) if f.abs() >= 10.0 => format!("{f:.2}"),
            (None, Some(f)) => format!("{f:.4}"),
            _ => n.to_string(),
        },
        serde_json::Value::String(s) => s.clone(),
        serde_json::Value::Null => "—".into(),
        other => other.to_string(),
    }
}

/// (dotted key, value) for every leaf of a JSON object, nested objects flattened.
fn leaves(prefix: &str, v: &serde_json::Value, out: &mut Vec<(String, serde_json::Value)>) {
    match v {
        serde_json::Value::Object(map) => {
            for (k, x) in map {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                leaves(&key, x, out);
            }
        }
        _ => out.push((prefix.to_string(), v.clone())),
    }
}

pub struct Page {
    body: String,
    head: String,
}

impl Page {
    pub fn new(title: &str, style: &str) -> Self {
        let head = format!(
            "<!DOCTYPE html><html lang=\"en\"><head><meta charset=\"utf-8\"><meta name=\"viewport\" content=\"width=device-width\"><title>{}</title><style>{style}</style></head><body>",
            escape(title)
        );
        let body = format!("<h1>{}</h1>", escape(title));
        Page { head, body }
    }

    /// The stages that failed their check (`status` in `metrics.json`), first on the page.
    pub fn failures(&mut self, metrics: &serde_json::Value) {
        let Some(status) = metrics.get("status").and_then(|s| s.as_object()) else { return };
        let failed: Vec<(&String, &str)> =
            status.iter().filter_map(|(stage, v)| Some((stage, v.as_str()?.strip_prefix("failed: ")?))).collect();
        if failed.is_empty() {
            return;
        }
        self.body.push_str("<section id=\"failure\" class=\"failure\"><h2>The run stopped</h2>");
        for (stage, why) in failed {
            let _ = write!(self.body, "<p><b>{}</b>: {}</p>", escape(stage), escape(why));
        }
        self.body.push_str("</section>");
    }

    /// The headline figures in one line.
    pub fn headline(&mut self, metrics: &serde_json::Value) {
        let get = |p: &str| metrics.pointer(p).and_then(|v| v.as_f64());
        let mut headline = Vec::new();
        if let Some(f) = get("/evaluation/fscore") {
            headline.push(format!("mesh F-score (5 cm) <b>{f:.3}</b>"));
        }
        if let Some(f) = get("/evaluation/objects_fscore") {
            headline.push(format!("objects F-score <b>{f:.3}</b>"));
        }
        if let Some(f) = get("/evaluation/chamfer") {
            headline.push(format!("Chamfer <b>{f:.4}</b>"));
        }
        if let Some(p) = get("/prior/heldout_psnr") {
            headline.push(format!("prior held-out PSNR <b>{p:.2} dB</b>"));
        }
        if let Some(p) = get("/surface/heldout_psnr") {
            headline.push(format!("surface held-out PSNR <b>{p:.2} dB</b>"));
        }
        let secs: f64 = ["/prior/train_seconds", "/surface/train_seconds"].iter().filter_map(|p| get(p)).sum();
        if secs > 0.0 {
            headline.push(format!("training <b>{:.1} min</b>", secs / 60.0));
        }
        let _ = write!(self.body, "<p class=\"headline\" id=\"headline\">{}</p>", headline.join(" · "));
    }

    /// One table per stage: the labelled figures, then the rest folded away.
    pub fn metrics(&mut self, metrics: &serde_json::Value) {
        self.body.push_str("<section id=\"metrics\"><h2>Metrics</h2><div class=\"tables\">");
        for (section, title) in [
            ("evaluation", "Mesh against the ground truth"),
            ("prior", "Prior"),
            ("survey", "The prior along the training rays"),
            ("surface", "Surface"),
        ] {
            let Some(v) = metrics.get(section).filter(|v| v.is_object()) else { continue };
            let mut rows = Vec::new();
            leaves("", v, &mut rows);
            let (main, rest): (Vec<_>, Vec<_>) = rows.into_iter().partition(|(k, _)| label(k).is_some());
            let _ = write!(
                self.body,
                "<div class=\"stage\"><table class=\"metrics\" data-section=\"{section}\"><caption>{title}</caption>"
            );
            for (k, val) in &main {
                self.row(section, k, label(k).unwrap_or(k), &format_value(val));
            }
            self.body.push_str("</table>");
            if !rest.is_empty() {
                self.body.push_str("<details><summary>all figures</summary><table class=\"metrics\">");
                for (k, val) in &rest {
                    let text = format_value(val);
                    if text.len() > 60 {
                        let _ = write!(
                            self.body,
                            "<tr><td colspan=\"2\" class=\"note\"><b>{}</b>: {}</td></tr>",
                            escape(k),
                            escape(&text)
                        );
                    } else {
                        self.row(section, k, &k.replace('_', " "), &text);
                    }
                }
                self.body.push_str("</table></details>");
            }
            self.body.push_str("</div>");
        }
        self.body.push_str("</div>");
        let adapted: Vec<&str> = metrics
            .get("surface_adapted")
            .and_then(|v| v.as_array())
            .map(|a| a.iter().filter_map(|x| x.as_str()).collect())
            .unwrap_or_default();
        if !adapted.is_empty() {
            self.body.push_str("<p class=\"note\" id=\"surface-adapted\">Surface preset adapted to the prior: ");
            self.body.push_str(&adapted.iter().map(|a| escape(a)).collect::<Vec<_>>().join("; "));
            self.body.push_str(".</p>");
        }
        self.body.push_str("</section>");
    }

    fn row(&mut self, section: &str, key: &str, name: &str, value: &str) {
        let _ = write!(
            self.body,
            "<tr data-key=\"{section}.{}\"><th>{}</th><td>{}</td></tr>",
            escape(key),
            escape(name),
            escape(value)
        );
    }

    /// The 3D view: a canvas, its controls, the mesh data and the viewer script.
    pub fn viewer(&mut self, mesh: &serde_json::Value, counts: Option<(usize, usize)>, script: &str) {
        self.body.push_str("<section id=\"mesh\"><h2>Mesh</h2>");
        match counts {
            Some((shown, full)) if shown < full => {
                let _ = write!(
                    self.body,
                    "<p>{shown} of the mesh's {full} faces are shown (merged by vertex clustering); the full mesh is <code>surface/mesh.ply</code>.</p>"
                );
            }
            Some((shown, _)) => {
                let _ = write!(self.body, "<p>All {shown} faces of <code>surface/mesh.ply</code>.</p>");
            }
            None => self.body.push_str("<p>No mesh yet.</p>"),
        }
        self.body.push_str(
            "<div class=\"viewer\"><canvas id=\"viewer\" width=\"800\" height=\"560\"></canvas>\
             <div class=\"controls\"><button id=\"reset\">Reset view</button>\
             <label><input type=\"checkbox\" id=\"colors\" checked> vertex colours</label>\
             <label><input type=\"checkbox\" id=\"cull\" checked> hide back faces (see into rooms)</label>\
             <a id=\"download\" download=\"mesh-preview.glb\" hidden>download the mesh shown (.glb)</a></div>\
             <p id=\"viewer-status\">The 3D view needs JavaScript and WebGL 2.</p>\
             <p class=\"hint\">Drag to rotate, wheel to zoom, shift-drag or right-drag to pan, double-click to reset.</p></div>",
        );
        // `</` cannot appear in JSON made of numbers, base64 and plain keys, so the block
        // cannot close the script element early.
        let _ = write!(
            self.body,
            "<script type=\"application/json\" id=\"mesh-data\">{mesh}</script><script>{script}</script></section>"
        );
    }

    pub fn charts(&mut self, charts: &[String]) {
        let drawn: Vec<&String> = charts.iter().filter(|c| !c.is_empty()).collect();
        if drawn.is_empty() {
            return;
        }
        self.body.push_str("<section id=\"curves\"><h2>Training curves</h2><div class=\"charts\">");
        for c in drawn {
            self.body.push_str(c);
        }
        self.body.push_str("</div></section>");
    }

    /// One row per held-out view: (frame name, [(caption, PNG data URI)]).
    pub fn views(&mut self, rows: &[(String, Vec<(String, Option<String>)>)]) {
        if rows.is_empty() {
            return;
        }
        self.body.push_str("<section id=\"views\"><h2>Held-out views</h2>");
        for (frame, cells) in rows {
            let _ = write!(self.body, "<div class=\"row\"><h3>view {}</h3><div class=\"cells\">", escape(frame));
            for (caption, uri) in cells {
                if let Some(u) = uri {
                    let _ = write!(
                        self.body,
                        "<figure><img src=\"{u}\" alt=\"{c}\"><figcaption>{c}</figcaption></figure>",
                        c = escape(caption)
                    );
                }
            }
            self.body.push_str("</div></div>");
        }
        self.body.push_str("</section>");
    }

    pub fn configs(&mut self, configs: &[(String, String)]) {
        if configs.is_empty() {
            return;
        }
        self.body.push_str("<section id=\"config\"><h2>Configuration</h2>");
        for (name, text) in configs {
            let _ = write!(
                self.body,
                "<details><summary>{} (config.toml)</summary><pre>{}</pre></details>",
                escape(name),
                escape(text)
            );
        }
        self.body.push_str("</section>");
    }

    pub fn finish(self) -> String {
        format!("{}{}</body></html>\n", self.head, self.body)
    }
}
