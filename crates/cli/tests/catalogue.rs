//! The catalogue of bad inputs, run as a user runs the binary: hundreds of malformed or
//! absurd datasets, meshes, configurations, model files and flags, each generated from a
//! valid fixture by one change. Every case must end cleanly: exit 1 (bad input) or 2
//! (usage), a message naming the file or flag, no panic, no output under a final name,
//! and no child process above 2 GB of memory.

use serde_json::{json, Value};
use std::path::{Path, PathBuf};
use std::process::Command;

/// Peak memory allowed to any one case (resident set, bytes).
const PEAK_LIMIT: u64 = 2 << 30;

struct Case {
    name: String,
    args: Vec<String>,
    /// At least one must appear in the error message: the file or flag at fault.
    names: Vec<String>,
    /// Paths that must not exist afterwards (outputs under their final names).
    no_output: Vec<PathBuf>,
}

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_string()
}

fn nerfprior(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_nerfprior")).args(args).output().expect("running nerfprior")
}

/// The largest resident set of any child waited for so far (bytes).
#[cfg(target_os = "linux")]
fn children_peak() -> u64 {
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut u) };
    u.ru_maxrss as u64 * 1024
}

#[cfg(not(target_os = "linux"))]
fn children_peak() -> u64 {
    0
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let t = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &t);
        } else {
            std::fs::copy(e.path(), t).unwrap();
        }
    }
}

/// Builds the cases in numbered folders under `root`, each a copy of a fixture with one
/// change.
struct Catalogue {
    root: PathBuf,
    cases: Vec<Case>,
}

impl Catalogue {
    /// A fresh folder for the next case, a copy of `fixture`.
    fn copy(&self, fixture: &Path) -> PathBuf {
        let dir = self.root.join(format!("case{:04}", self.cases.len()));
        copy_dir(fixture, &dir);
        dir
    }

    fn add(&mut self, name: impl Into<String>, args: &[String], names: &[&str], no_output: &[PathBuf]) {
        self.cases.push(Case {
            name: name.into(),
            args: args.to_vec(),
            names: names.iter().map(|n| n.to_string()).collect(),
            no_output: no_output.to_vec(),
        });
    }

    /// `inspect` of a copy of `fixture` whose file `rel` is rewritten by `edit`; the
    /// message must name `names` (the file by default).
    fn inspect_edited(&mut self, name: String, fixture: &Path, rel: &str, names: &[&str], edit: impl FnOnce(&Path)) {
        self.edited(name, fixture, rel, names, false, edit)
    }

    /// [`Catalogue::inspect_edited`] for what only decoding finds (pixels, cue arrays):
    /// `prior --iters 1`, which loads every image and cue before it trains.
    fn decode_edited(&mut self, name: String, fixture: &Path, rel: &str, names: &[&str], edit: impl FnOnce(&Path)) {
        self.edited(name, fixture, rel, names, true, edit)
    }

    fn edited(
        &mut self,
        name: String,
        fixture: &Path,
        rel: &str,
        names: &[&str],
        decode: bool,
        edit: impl FnOnce(&Path),
    ) {
        let dir = self.copy(fixture);
        edit(&dir.join(rel));
        let file = Path::new(rel).file_name().unwrap().to_str().unwrap().to_string();
        let names: Vec<&str> = if names.is_empty() { vec![file.as_str()] } else { names.to_vec() };
        if decode {
            let run = dir.join("run");
            let args = ["prior".into(), s(&dir), "--out".into(), s(&run), "--iters".into(), "1".into()];
            self.add(name, &args, &names, &[run.join("prior.safetensors"), run.join("metrics.json")]);
        } else {
            self.add(name, &["inspect".into(), s(&dir)], &names, &[]);
        }
    }
}

fn edit_json(path: &Path, f: impl FnOnce(&mut Value)) {
    let mut v: Value = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(path, serde_json::to_string(&v).unwrap()).unwrap();
}

/// Cuts a file to `keep` of its length.
fn truncate(path: &Path, keep: f64) {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    std::fs::write(path, &bytes[..(bytes.len() as f64 * keep) as usize]).unwrap();
}

fn replace_text(path: &Path, from: &str, to: &str) {
    let text = std::fs::read_to_string(path).unwrap();
    assert!(text.contains(from), "{} has no {from:?}", path.display());
    std::fs::write(path, text.replacen(from, to, 1)).unwrap();
}

/// Values no camera, pose or count can have, as JSON.
fn absurd_numbers() -> Vec<(&'static str, Value)> {
    vec![
        ("zero", json!(0)),
        ("negative", json!(-1)),
        ("huge", json!(1e30)),
        ("minus huge", json!(-1e30)),
        ("tiny", json!(1e-30)),
        ("a string", json!("abc")),
        ("a list", json!([])),
        ("a bool", json!(true)),
    ]
}

fn transforms_cases(c: &mut Catalogue, room: &Path) {
    // Every field of frame 0's camera, each with each absurd value.
    for field in ["fl_x", "fl_y", "cx", "cy", "w", "h"] {
        for (what, v) in absurd_numbers() {
            if field.starts_with('c') && (what == "tiny" || what == "zero") {
                continue; // a principal point on the image's border is odd but possible
            }
            c.inspect_edited(format!("transforms.json {field} {what}"), room, "transforms.json", &[], |p| {
                edit_json(p, |j| j["frames"][0][field] = v.clone())
            });
        }
    }
    for field in ["k1", "k2", "k3", "p1", "p2"] {
        for (what, v) in [("1e6", json!(1e6)), ("-1e6", json!(-1e6)), ("a string", json!("x")), ("a list", json!([1]))]
        {
            c.inspect_edited(format!("transforms.json {field} {what}"), room, "transforms.json", &[], |p| {
                edit_json(p, |j| j["frames"][0][field] = v.clone())
            });
        }
    }
    for (what, v) in [
        ("empty", json!([])),
        ("3x3", json!([[1, 0, 0], [0, 1, 0], [0, 0, 1]])),
        ("zeros", json!([[0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]])),
        ("scaled rotation", json!([[2, 0, 0, 0], [0, 2, 0, 0], [0, 0, 2, 0], [0, 0, 0, 1]])),
        ("huge translation", json!([[1, 0, 0, 1e30], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])),
        ("strings", json!([["a", 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])),
        ("a number", json!(1)),
        ("mirrored", json!([[-1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])),
    ] {
        c.inspect_edited(format!("transforms.json transform_matrix {what}"), room, "transforms.json", &[], |p| {
            edit_json(p, |j| j["frames"][0]["transform_matrix"] = v.clone())
        });
    }
    for (what, v, names) in [
        ("missing image", json!("rgb/none.png"), vec!["none.png"]),
        ("a folder", json!("rgb"), vec!["rgb"]),
        ("empty", json!(""), vec!["frame 0"]),
        ("a number", json!(5), vec!["transforms.json"]),
        ("outside", json!("../../../no/such.png"), vec!["such.png"]),
    ] {
        c.inspect_edited(format!("transforms.json file_path {what}"), room, "transforms.json", &names, |p| {
            edit_json(p, |j| j["frames"][0]["file_path"] = v.clone())
        });
    }
    for (what, v) in [("missing", json!("depth/none.png")), ("a folder", json!("depth")), ("a number", json!(3))] {
        c.inspect_edited(format!("transforms.json depth_path {what}"), room, "transforms.json", &["depth"], |p| {
            edit_json(p, |j| j["frames"][0]["depth_path"] = v.clone())
        });
    }
    for (what, v) in [("zero", json!(0)), ("negative", json!(-1)), ("a string", json!("x")), ("huge", json!(1e300))] {
        c.inspect_edited(format!("transforms.json integer_depth_scale {what}"), room, "transforms.json", &[], |p| {
            edit_json(p, |j| j["integer_depth_scale"] = v.clone())
        });
    }
    for (what, v) in [("huge", json!(1e30)), ("tiny", json!(1e-30)), ("negative", json!(-1)), ("a string", json!("x"))]
    {
        c.inspect_edited(format!("transforms.json aabb_scale {what}"), room, "transforms.json", &[], |p| {
            edit_json(p, |j| j["aabb_scale"] = v.clone())
        });
    }
    for (what, v) in [("unknown", json!("EQUIRECTANGULAR")), ("made up", json!("FOO")), ("a number", json!(5))] {
        c.inspect_edited(format!("transforms.json camera_model {what}"), room, "transforms.json", &[], |p| {
            edit_json(p, |j| j["camera_model"] = v.clone())
        });
    }
    for (what, v) in [("empty", json!([])), ("an object", json!({})), ("a string", json!("x")), ("null", Value::Null)] {
        c.inspect_edited(format!("transforms.json frames {what}"), room, "transforms.json", &["frames"], |p| {
            edit_json(p, |j| j["frames"] = v.clone())
        });
    }
    c.inspect_edited("transforms.json top-level list".into(), room, "transforms.json", &[], |p| {
        std::fs::write(p, "[1, 2, 3]").unwrap()
    });
    c.inspect_edited("transforms.json empty".into(), room, "transforms.json", &[], |p| std::fs::write(p, "").unwrap());
    c.inspect_edited("transforms.json binary".into(), room, "transforms.json", &[], |p| {
        std::fs::write(p, [0u8, 159, 146, 150, 255, 0, 1]).unwrap()
    });
    for k in 1..=12 {
        c.inspect_edited(format!("transforms.json cut at {k}/13"), room, "transforms.json", &[], |p| {
            truncate(p, k as f64 / 13.0)
        });
    }
}

fn image_cases(c: &mut Catalogue, room: &Path) {
    let png = "rgb/0000.png";
    for k in [0.0, 0.1, 0.5, 0.9] {
        c.decode_edited(format!("image cut to {k}"), room, png, &[], |p| truncate(p, k));
    }
    c.decode_edited("image of text".into(), room, png, &[], |p| std::fs::write(p, "not an image").unwrap());
    c.decode_edited("image of another size".into(), room, png, &[], |p| image::RgbImage::new(7, 5).save(p).unwrap());
    c.decode_edited("image header claiming 100000 × 100000".into(), room, png, &[], |p| {
        // A PNG whose IHDR declares a size no budget holds, with no data after it.
        let mut b = std::fs::read(p).unwrap();
        b[16..20].copy_from_slice(&100_000u32.to_be_bytes());
        b[20..24].copy_from_slice(&100_000u32.to_be_bytes());
        std::fs::write(p, b).unwrap();
    });
    let depth = "depth/0000.png";
    for k in [0.0, 0.3] {
        c.decode_edited(format!("depth cut to {k}"), room, depth, &[], |p| truncate(p, k));
    }
    c.decode_edited("depth of text".into(), room, depth, &[], |p| std::fs::write(p, "x").unwrap());
}

fn monosdf_cases(c: &mut Catalogue, room: &Path) {
    let mono = room.join("monosdf");
    let arrays = data::npy::read_npz(&mono.join("cameras.npz")).unwrap();
    let write = |p: &Path, arrays: &std::collections::BTreeMap<String, data::npy::NpyArray>| {
        let list: Vec<(String, data::npy::NpyArray)> = arrays.clone().into_iter().collect();
        data::npy::write_npz(p, &list).unwrap();
    };
    let f64s = |shape: Vec<usize>, v: Vec<f64>| data::npy::NpyArray::f64(shape, v);
    let mut variants: Vec<(&str, Box<dyn Fn(&mut std::collections::BTreeMap<String, data::npy::NpyArray>)>)> = vec![
        (
            "world_mat_0 of shape (3,)",
            Box::new(move |a| {
                a.insert("world_mat_0".into(), f64s(vec![3], vec![1.0; 3]));
            }),
        ),
        (
            "world_mat_0 of NaN",
            Box::new(move |a| {
                a.insert("world_mat_0".into(), f64s(vec![4, 4], vec![f64::NAN; 16]));
            }),
        ),
        (
            "world_mat_0 of zeros",
            Box::new(move |a| {
                a.insert("world_mat_0".into(), f64s(vec![4, 4], vec![0.0; 16]));
            }),
        ),
        (
            "scale_mat_0 singular",
            Box::new(move |a| {
                a.insert("scale_mat_0".into(), f64s(vec![4, 4], vec![0.0; 16]));
            }),
        ),
        (
            "scale_mat_0 of infinities",
            Box::new(move |a| {
                a.insert("scale_mat_0".into(), f64s(vec![4, 4], vec![f64::INFINITY; 16]));
            }),
        ),
        (
            "world_mat_1 missing",
            Box::new(|a| {
                a.remove("world_mat_1");
            }),
        ),
        ("every matrix missing", Box::new(|a| a.clear())),
    ];
    variants.push((
        "scale_mat_2 unlike scale_mat_0",
        Box::new(|a| {
            let mut m = a["scale_mat_0"].to_f64();
            m[0] *= 3.0;
            a.insert("scale_mat_2".into(), data::npy::NpyArray::f64(vec![4, 4], m));
        }),
    ));
    for (what, f) in variants {
        let dir = c.copy(&mono);
        let mut a = arrays.clone();
        f(&mut a);
        write(&dir.join("cameras.npz"), &a);
        c.add(format!("cameras.npz {what}"), &["inspect".into(), s(&dir)], &["cameras.npz"], &[]);
    }
    for k in [0.0, 0.2, 0.6, 0.95] {
        c.inspect_edited(format!("cameras.npz cut to {k}"), &mono, "cameras.npz", &[], |p| truncate(p, k));
    }
    for (what, bytes) in [("not a zip", b"PK\x03\x04 garbage".to_vec()), ("text", b"cameras".to_vec())] {
        c.inspect_edited(format!("cameras.npz {what}"), &mono, "cameras.npz", &[], |p| {
            std::fs::write(p, &bytes).unwrap()
        });
    }
    // Each cue file, cut or replaced by a header of another dtype or shape.
    for cue in ["000000_depth.npy", "000000_normal.npy", "000000_mask.npy"] {
        for k in [0.0, 0.05, 0.5] {
            c.decode_edited(format!("{cue} cut to {k}"), &mono, cue, &[], |p| truncate(p, k));
        }
        c.decode_edited(format!("{cue} of the wrong shape"), &mono, cue, &[], |p| {
            data::npy::write_npy_file(p, &data::npy::NpyArray::f32(vec![3, 2], vec![0.0; 6])).unwrap()
        });
        c.decode_edited(format!("{cue} of an unsupported dtype"), &mono, cue, &[], |p| {
            let mut b = std::fs::read(p).unwrap();
            let at = b.windows(3).position(|w| w == b"<f4" || w == b"|u1" || w == b"|b1" || w == b"<f8").unwrap();
            b[at..at + 3].copy_from_slice(b"<c8");
            std::fs::write(p, b).unwrap();
        });
        c.decode_edited(format!("{cue} claiming a huge shape"), &mono, cue, &[], |p| {
            let mut header = "{'descr': '<f4', 'fortran_order': False, 'shape': (99999999999, 99999), }".to_string();
            while !(10 + header.len() + 1).is_multiple_of(64) {
                header.push(' ');
            }
            header.push('\n');
            let mut b = b"\x93NUMPY\x01\x00".to_vec();
            b.extend_from_slice(&(header.len() as u16).to_le_bytes());
            b.extend_from_slice(header.as_bytes());
            b.extend_from_slice(&[0u8; 64]);
            std::fs::write(p, b).unwrap();
        });
    }
}

fn colmap_cases(c: &mut Catalogue, colmap: &Path) {
    let cams = "sparse/0/cameras.txt";
    let text = std::fs::read_to_string(colmap.join(cams)).unwrap();
    let line = text.lines().find(|l| !l.starts_with('#')).unwrap().to_string();
    let fields: Vec<String> = line.split_whitespace().map(str::to_string).collect();
    // id MODEL w h params…
    for (i, what) in (2..fields.len()).map(|i| (i, format!("field {i}"))) {
        for bad in ["0", "-5", "1e30", "nan", "abc"] {
            if i >= 4 && i >= fields.len() - 2 && (bad == "0" || bad == "-5") {
                continue; // a zero or small negative distortion coefficient is a real lens
            }
            let mut f = fields.clone();
            f[i] = bad.into();
            let new = f.join(" ");
            c.inspect_edited(format!("cameras.txt {what} {bad}"), colmap, cams, &["cameras.txt"], |p| {
                replace_text(p, &line, &new)
            });
        }
    }
    for (what, new) in [
        ("an unknown model", line.replacen(&fields[1], "THIN_PRISM_FISHEYE", 1)),
        ("a made-up model", line.replacen(&fields[1], "NOPE", 1)),
        ("too few parameters", fields[..fields.len() - 1].join(" ")),
        ("too many parameters", format!("{line} 0.5")),
    ] {
        c.inspect_edited(format!("cameras.txt {what}"), colmap, cams, &["cameras.txt"], |p| {
            replace_text(p, &line, &new)
        });
    }
    let imgs = "sparse/0/images.txt";
    let text = std::fs::read_to_string(colmap.join(imgs)).unwrap();
    let line = text.lines().find(|l| !l.starts_with('#') && !l.trim().is_empty()).unwrap().to_string();
    let fields: Vec<String> = line.split_whitespace().map(str::to_string).collect();
    // IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME
    for (what, f) in [
        ("a zero quaternion", {
            let mut f = fields.clone();
            f[1..5].iter_mut().for_each(|x| *x = "0".into());
            f
        }),
        ("a NaN quaternion", {
            let mut f = fields.clone();
            f[1] = "nan".into();
            f
        }),
        ("an infinite translation", {
            let mut f = fields.clone();
            f[5] = "inf".into();
            f
        }),
        ("a text translation", {
            let mut f = fields.clone();
            f[6] = "up".into();
            f
        }),
        ("an unknown camera", {
            let mut f = fields.clone();
            f[8] = "99".into();
            f
        }),
        ("a missing image", {
            let mut f = fields.clone();
            f[9] = "none.png".into();
            f
        }),
        ("no name", fields[..9].to_vec()),
    ] {
        let new = f.join(" ");
        let names: &[&str] = if what == "a missing image" { &["none.png"] } else { &["images.txt"] };
        c.inspect_edited(format!("images.txt {what}"), colmap, imgs, names, |p| replace_text(p, &line, &new));
    }
    c.inspect_edited("images.txt empty".into(), colmap, imgs, &[], |p| std::fs::write(p, "").unwrap());
    c.inspect_edited("cameras.txt empty".into(), colmap, cams, &[], |p| std::fs::write(p, "").unwrap());
    c.inspect_edited("points3D.txt garbage".into(), colmap, "sparse/0/points3D.txt", &[], |p| {
        std::fs::write(p, "1 a b c\n").unwrap()
    });
}

fn rgbd_cases(c: &mut Catalogue, frames: &Path, nrgbd: &Path) {
    let pose = "rgbd-frames/frame-000000.pose.txt";
    for (what, text) in [
        ("three rows", "1 0 0 0\n0 1 0 0\n0 0 1 0\n"),
        ("NaN", "nan 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"),
        ("zeros", "0 0 0 0\n0 0 0 0\n0 0 0 0\n0 0 0 1\n"),
        ("words", "a b c d\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"),
        ("empty", ""),
    ] {
        c.inspect_edited(format!("7-Scenes pose {what}"), frames, pose, &[], |p| std::fs::write(p, text).unwrap());
    }
    for (what, text) in [("zero focal", "0 0 16\n0 0 12\n0 0 1\n"), ("words", "f\n"), ("empty", "")] {
        c.inspect_edited(format!("7-Scenes intrinsics {what}"), frames, "camera-intrinsics.txt", &[], |p| {
            std::fs::write(p, text).unwrap()
        });
    }
    c.inspect_edited("7-Scenes depth of 8 bits".into(), frames, "rgbd-frames/frame-000000.depth.png", &[], |p| {
        image::GrayImage::new(32, 24).save(p).unwrap()
    });
    c.inspect_edited("7-Scenes depth cut".into(), frames, "rgbd-frames/frame-000000.depth.png", &[], |p| {
        truncate(p, 0.3)
    });
    for (what, text) in [("a short line", "1 0 0\n"), ("NaN", "nan nan nan nan\n"), ("empty", "")] {
        c.inspect_edited(format!("Neural RGB-D poses {what}"), nrgbd, "poses.txt", &[], |p| {
            std::fs::write(p, text).unwrap()
        });
    }
    for (what, text) in [("zero", "0\n"), ("negative", "-3\n"), ("words", "focal\n"), ("empty", "")] {
        c.inspect_edited(format!("Neural RGB-D focal {what}"), nrgbd, "focal.txt", &[], |p| {
            std::fs::write(p, text).unwrap()
        });
    }
}

/// PLY and OBJ meshes given to `eval` (as prediction and as ground truth) and to `view`.
fn mesh_cases(c: &mut Catalogue, room: &Path, work: &Path) {
    let good = room.join("mesh_gt.ply");
    let ascii = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n";
    let mut bad: Vec<(String, Vec<u8>, &str)> = vec![
        ("empty".into(), Vec::new(), "ply"),
        ("text".into(), b"hello".to_vec(), "ply"),
        ("a header only".into(), b"ply\nformat ascii 1.0\nend_header\n".to_vec(), "ply"),
        ("an unknown format".into(), ascii.replace("ascii", "ebcdic").into_bytes(), "ply"),
        ("a lying vertex count".into(), ascii.replace("vertex 3", "vertex 1000000000000").into_bytes(), "ply"),
        ("a lying face count".into(), ascii.replace("face 1", "face 99999999999").into_bytes(), "ply"),
        ("an index out of range".into(), ascii.replace("3 0 1 2", "3 0 1 7").into_bytes(), "ply"),
        ("a negative index".into(), ascii.replace("3 0 1 2", "3 0 -1 2").into_bytes(), "ply"),
        ("a huge polygon".into(), ascii.replace("3 0 1 2", "255 0 1 2").into_bytes(), "ply"),
        ("NaN coordinates".into(), ascii.replace("1 0 0\n", "nan 0 0\n").into_bytes(), "ply"),
        (
            "coordinates of 1e30".into(),
            ascii.replace("0 0 0\n1 0 0\n0 1 0\n", "1e30 0 0\n0 1e30 0\n0 0 1e30\n").into_bytes(),
            "ply",
        ),
        ("words for coordinates".into(), ascii.replace("1 0 0\n", "one 0 0\n").into_bytes(), "ply"),
        (
            "no faces".into(),
            ascii
                .replace("element face 1\nproperty list uchar int vertex_indices\n", "")
                .replace("3 0 1 2\n", "")
                .into_bytes(),
            "ply",
        ),
        ("float indices".into(), ascii.replace("uchar int", "uchar float").into_bytes(), "ply"),
        ("no z".into(), ascii.replace("property float z\n", "").into_bytes(), "ply"),
        ("obj empty".into(), Vec::new(), "obj"),
        ("obj index out of range".into(), b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n".to_vec(), "obj"),
        ("obj index zero".into(), b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n".to_vec(), "obj"),
        ("obj words".into(), b"v a b c\nf 1 2 3\n".to_vec(), "obj"),
        ("obj NaN".into(), b"v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n".to_vec(), "obj"),
        ("obj no faces".into(), b"v 0 0 0\nv 1 0 0\n".to_vec(), "obj"),
    ];
    let body = std::fs::read(&good).unwrap();
    for k in [0.05, 0.3, 0.6, 0.99] {
        bad.push((format!("a binary mesh cut to {k}"), body[..(body.len() as f64 * k) as usize].to_vec(), "ply"));
    }
    for (i, (what, bytes, ext)) in bad.into_iter().enumerate() {
        let file = work.join(format!("bad{i:02}.{ext}"));
        std::fs::write(&file, bytes).unwrap();
        let name = file.file_name().unwrap().to_str().unwrap().to_string();
        let report = work.join(format!("eval{i:02}.json"));
        c.add(
            format!("eval --mesh: {what}"),
            &[
                "eval".into(),
                "--protocol".into(),
                "dtu-like".into(),
                "--mesh".into(),
                s(&file),
                "--gt".into(),
                s(&good),
                "--out".into(),
                s(&report),
            ],
            &[&name],
            std::slice::from_ref(&report),
        );
        c.add(
            format!("eval --gt: {what}"),
            &[
                "eval".into(),
                "--protocol".into(),
                "dtu-like".into(),
                "--mesh".into(),
                s(&good),
                "--gt".into(),
                s(&file),
                "--out".into(),
                s(&report),
            ],
            &[&name],
            &[report],
        );
        let views = work.join(format!("views{i:02}"));
        c.add(
            format!("view: {what}"),
            &["view".into(), s(&file), "--scene".into(), s(room), "--out".into(), s(&views)],
            &[&name],
            &[views.join("view_0000.png")],
        );
    }
}

/// Configuration files and flags of the training stages: refused before any training.
fn config_and_flag_cases(c: &mut Catalogue, room: &Path, work: &Path) {
    let prior_keys = [
        ("iterations = 0", "iterations"),
        ("iterations = -3", "iterations"),
        ("iterations = \"many\"", "iterations"),
        ("batch_rays = 0", "batch_rays"),
        ("batch_rays = 100000000000", "batch_rays"),
        ("voxels_final = 1e12", "voxels_final"),
        ("voxels_final = 1000000000000", "voxels_final"),
        ("appearance_components = 100000", "appearance_components"),
        ("density_components = 0", "density_components"),
        ("lr_grid = -0.1", "lr_grid"),
        ("lr_grid = nan", "lr_grid"),
        ("lr_mlp = inf", "lr_mlp"),
        ("mlp_hidden = 0", "mlp_hidden"),
        ("step_ratio = 0", "step_ratio"),
        ("no_such_key = 1", "no_such_key"),
        ("iterations = ", "prior.toml"),
        ("[[[", "prior.toml"),
        ("upsample_at = [2.0]", "upsample_at"),
        ("free_space_weight = -1", "free_space_weight"),
        ("depth_weight = nan", "depth_weight"),
    ];
    for (i, (line, names)) in prior_keys.into_iter().enumerate() {
        let cfg = work.join(format!("prior{i:02}.toml"));
        std::fs::write(&cfg, format!("{line}\n")).unwrap();
        let out = work.join(format!("prior-run{i:02}"));
        let name =
            if names == "prior.toml" { cfg.file_name().unwrap().to_str().unwrap().to_string() } else { names.into() };
        c.add(
            format!("prior --config with {line:?}"),
            &["prior".into(), s(room), "--out".into(), s(&out), "--config".into(), s(&cfg)],
            &[&name],
            &[out.join("prior.safetensors"), out.join("metrics.json")],
        );
    }
    let surface_keys = [
        ("iterations = 0", "iterations"),
        ("batch_rays = 0", "batch_rays"),
        ("batch_rays = 100000000000", "batch_rays"),
        ("mesh_resolution = 100000", "mesh_resolution"),
        ("mesh_resolution = 0", "mesh_resolution"),
        ("sections = 0", "sections"),
        ("lr_grid = -1", "lr_grid"),
        ("lambda_eikonal = nan", "lambda_eikonal"),
        ("grid_log2_size = 64", "grid_log2_size"),
        ("field = \"octree\"", "field"),
        ("no_such_key = 1", "no_such_key"),
        ("[multiview]\nk = 0\nenabled = true", "k"),
        ("[depth]\nweight = -1", "weight"),
        ("warmup = 2", "warmup"),
        ("background = \"random\"", "background"),
    ];
    for (i, (line, names)) in surface_keys.into_iter().enumerate() {
        let cfg = work.join(format!("surface{i:02}.toml"));
        std::fs::write(&cfg, format!("{line}\n")).unwrap();
        let out = work.join(format!("surface-run{i:02}"));
        c.add(
            format!("surface --config with {line:?}"),
            &["surface".into(), s(room), "--out".into(), s(&out), "--config".into(), s(&cfg)],
            &[names],
            &[out.join("mesh.ply"), out.join("metrics.json")],
        );
    }
    // Configuration overlays of the suite, refused before any scene is generated or run.
    let (bench_prior, bench_surface) = (work.join("bench-prior.toml"), work.join("bench-surface.toml"));
    std::fs::write(&bench_prior, "no_such_key = 1\n").unwrap();
    std::fs::write(&bench_surface, "warmup = 2\n").unwrap();
    let (bench_prior, bench_surface) = (s(&bench_prior), s(&bench_surface));
    let out = s(&work.join("flag-run"));
    let r = s(room);
    let gt = s(&room.join("mesh_gt.ply"));
    let photos = s(&room.join("rgb"));
    let tsdf_out = s(&work.join("t.ply"));
    let flags: Vec<(Vec<&str>, &str)> = vec![
        (vec!["prior", &r, "--out", &out, "--downscale", "0"], "--downscale"),
        (vec!["prior", &r, "--out", &out, "--downscale=-1"], "--downscale"),
        (vec!["prior", &r, "--out", &out, "--downscale", "abc"], "--downscale"),
        (vec!["prior", &r, "--out", &out, "--downscale", "1000"], "downscale"),
        (vec!["prior", &r, "--out", &out, "--iters", "0"], "--iters"),
        (vec!["prior", &r, "--out", &out, "--batch", "0"], "--batch"),
        (vec!["prior", &r, "--out", &out, "--batch", "100000000"], "--batch|batch_rays"),
        (vec!["prior", &r, "--out", &out, "--holdout-every", "0"], "--holdout-every"),
        (vec!["prior", &r, "--out", &out, "--holdout-every", "1"], "--holdout-every"),
        (vec!["prior", &r, "--out", &out, "--preset", "outdoor"], "--preset"),
        (vec!["prior", &r, "--out", &out, "--quality", "ultra"], "--quality"),
        (vec!["prior", &r, "--out", &out, "--no-such-flag"], "--no-such-flag"),
        (vec!["prior", "/no/such/data", "--out", &out], "/no/such/data"),
        (vec!["surface", &r, "--out", &out, "--prior", "/no/such/prior"], "/no/such/prior"),
        (vec!["surface", &r, "--out", &out, "--field", "octree"], "--field"),
        (vec!["reconstruct", &r, "--out", &out, "--gt", "/no/such.ply"], "such.ply"),
        (vec!["reconstruct", &r, "--out", &out, "--mesh-res", "0"], "--mesh-res"),
        (vec!["reconstruct", &r, "--out", &out, "--export", "mesh.stl"], "mesh.stl"),
        (vec!["mesh", "/no/such/run", "--res", "64"], "/no/such/run"),
        (vec!["survey", &r, "--prior", "/no/such/prior"], "/no/such/prior"),
        (vec!["synth", "room", "--out", &out, "--views", "0"], "--views"),
        (vec!["synth", "room", "--out", &out, "--width", "0"], "--width"),
        (vec!["synth", "room", "--out", &out, "--width", "100000", "--height", "100000"], "--width"),
        (vec!["synth", "castle", "--out", &out], "castle"),
        (vec!["bench", "engine", "--threads", "0"], "--threads"),
        (vec!["bench", "engine", "--scale", "0"], "--scale"),
        (vec!["bench", "engine", "--scale", "nan"], "--scale"),
        (vec!["bench", "suite", "--out", &out, "--prior-config", "/no/such/prior.toml"], "/no/such/prior.toml"),
        (vec!["bench", "suite", "--out", &out, "--prior-config", &bench_prior], "no_such_key"),
        (vec!["bench", "suite", "--out", &out, "--surface-config", &bench_surface], "warmup"),
        (vec!["eval", "--protocol", "dtu-like", "--mesh", "/no/a.ply", "--gt", "/no/b.ply"], "a.ply"),
        (vec!["eval", "--mesh", &gt, "--gt", &gt, "--protocol", "nope"], "nope"),
        (vec!["view", &gt, "--scene", "/no/such/scene", "--out", &out], "/no/such/scene"),
        (vec!["tsdf", &r, "--out", &tsdf_out, "--voxel", "0"], "--voxel"),
        (vec!["tsdf", &r, "--out", &tsdf_out, "--voxel=-1"], "--voxel"),
        (vec!["tsdf", &r, "--out", &tsdf_out, "--voxel", "0.00001"], "voxel"),
        (vec!["prepare", "/no/such/photos", "--out", &out], "/no/such/photos"),
        (vec!["prepare", &photos, "--out", &out, "--fps", "0"], "--fps"),
        (vec!["prepare", &photos, "--out", &out, "--max-frames", "1"], "--max-frames"),
        (vec!["report", "/no/such/run"], "/no/such/run"),
        (vec!["inspect", &photos], "rgb"),
    ];
    for (args, name) in flags {
        let args: Vec<String> = args.into_iter().map(str::to_string).collect();
        let names: Vec<&str> = name.split('|').collect();
        c.add(format!("flags {:?}", &args[..args.len().min(6)]), &args, &names, &[work.join("flag-run/metrics.json")]);
    }
}

#[test]
fn every_bad_input_of_the_catalogue_ends_cleanly() {
    let tmp = tempfile::tempdir().unwrap();
    let fixtures = tmp.path().join("fixtures");
    let room = fixtures.join("room");
    let o = nerfprior(&["synth", "room", "--out", &s(&room), "--views", "6", "--width", "32", "--height", "24"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let scene = data::load(&room, &data::LoadOptions::default()).unwrap();
    let (colmap, frames, nrgbd) = (fixtures.join("colmap"), fixtures.join("frames"), fixtures.join("nrgbd"));
    data::formats::colmap::write(&scene, &colmap).unwrap();
    data::formats::rgbd_frames::write(&scene, &frames).unwrap();
    data::formats::neural_rgbd::write(&scene, &nrgbd).unwrap();
    for f in [&colmap, &frames, &nrgbd] {
        let o = nerfprior(&["inspect", &s(f)]);
        assert!(o.status.success(), "fixture {}: {}", f.display(), String::from_utf8_lossy(&o.stderr));
    }
    let work = tmp.path().join("work");
    std::fs::create_dir_all(&work).unwrap();
    let mut c = Catalogue { root: tmp.path().join("cases"), cases: Vec::new() };
    transforms_cases(&mut c, &room);
    image_cases(&mut c, &room);
    monosdf_cases(&mut c, &room);
    colmap_cases(&mut c, &colmap);
    rgbd_cases(&mut c, &frames, &nrgbd);
    mesh_cases(&mut c, &room, &work);
    config_and_flag_cases(&mut c, &room, &work);
    assert!(c.cases.len() >= 300, "the catalogue holds {} cases", c.cases.len());

    let mut failures = Vec::new();
    let mut peak = children_peak();
    for case in &c.cases {
        let o = Command::new(env!("CARGO_BIN_EXE_nerfprior"))
            .args(&case.args)
            .env("RUST_BACKTRACE", "0")
            .output()
            .expect("running nerfprior");
        let err = String::from_utf8_lossy(&o.stderr);
        let mut why = Vec::new();
        if !matches!(o.status.code(), Some(1) | Some(2)) {
            why.push(format!("exit {:?}", o.status.code()));
        }
        if err.contains("panicked") {
            why.push("a panic".into());
        }
        if !case.names.iter().any(|n| err.contains(n.as_str())) {
            why.push(format!("the message names none of {:?}", case.names));
        }
        if let Some(p) = case.no_output.iter().find(|p| p.exists()) {
            why.push(format!("{} was written", p.display()));
        }
        let now = children_peak();
        if now > peak.max(PEAK_LIMIT) {
            why.push(format!("{} MB of memory", now >> 20));
        }
        peak = peak.max(now);
        if !why.is_empty() {
            let last = err.lines().rfind(|l| !l.trim().is_empty()).unwrap_or("").to_string();
            failures.push(format!("{}: {} (stderr: {last})", case.name, why.join(", ")));
        }
    }
    eprintln!("{} cases, peak memory of a case {} MB", c.cases.len(), peak >> 20);
    assert!(failures.is_empty(), "{} of {} cases failed:\n{}", failures.len(), c.cases.len(), failures.join("\n"));
}
