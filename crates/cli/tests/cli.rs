//! The `nerfprior` binary as a user runs it: exit codes, messages, JSON output.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn nerfprior(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nerfprior")).args(args).output().expect("running nerfprior")
}

/// `nerfprior synth KIND --out OUT` at a small size.
fn synth(out: &Path, kind: &str, views: u32, width: u32, height: u32) -> Output {
    let (v, w, h) = (views.to_string(), width.to_string(), height.to_string());
    nerfprior(&["synth", kind, "--out", out.to_str().unwrap(), "--views", &v, "--width", &w, "--height", &h])
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "command failed: {}", stderr(o));
    serde_json::from_slice(&o.stdout)
        .unwrap_or_else(|e| panic!("stdout is not JSON ({e}): {}", String::from_utf8_lossy(&o.stdout)))
}

fn shared_data(name: &str) -> Option<PathBuf> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data").join(name);
    if p.exists() {
        Some(p)
    } else {
        eprintln!("skipping: ../shared/data/{name} not found");
        None
    }
}

#[test]
fn inspect_real_datasets_as_json() {
    for (name, format, frames, w, h, depth) in [
        ("fox", "transforms-json", 67, 1080, 1920, false),
        ("lego", "transforms-json", 100, 800, 800, false),
        ("7scenes-50", "rgbd-frames", 50, 640, 480, true),
    ] {
        let Some(p) = shared_data(name) else { continue };
        let v = json(&nerfprior(&["inspect", p.to_str().unwrap(), "--json"]));
        assert_eq!(v["format"], format, "{name}");
        assert_eq!(v["frames"], frames, "{name}");
        assert_eq!((v["width"].as_u64(), v["height"].as_u64()), (Some(w), Some(h)), "{name}");
        assert_eq!(v["has_depth"], depth, "{name}");
        let text = nerfprior(&["inspect", p.to_str().unwrap()]);
        assert!(text.status.success() && String::from_utf8_lossy(&text.stdout).contains("intrinsics"));
    }
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nothing-here");
    let o = nerfprior(&["inspect", missing.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("nothing-here") && !stderr(&o).contains("panicked"), "{}", stderr(&o));
    std::fs::write(dir.path().join("transforms.json"), "{\"frames\": [").unwrap();
    let o = nerfprior(&["inspect", dir.path().to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("transforms.json") && stderr(&o).contains("invalid JSON"), "{}", stderr(&o));
    let o = nerfprior(&["inspect"]);
    assert_eq!(o.status.code(), Some(2), "usage errors exit with 2");
}

#[test]
fn synth_writes_both_formats_and_inspect_reads_them() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("room");
    let o = synth(&out, "room", 4, 64, 48);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.join("mesh_gt.ply").is_file() && out.join("scene.json").is_file());
    let v = json(&nerfprior(&["inspect", out.to_str().unwrap(), "--json"]));
    assert_eq!(
        (v["format"].as_str(), v["frames"].as_u64(), v["width"].as_u64()),
        (Some("transforms-json"), Some(4), Some(64))
    );
    assert_eq!(v["has_depth"], true);
    assert_eq!(v["kind"], "indoor");
    let m = json(&nerfprior(&["inspect", out.join("monosdf").to_str().unwrap(), "--json"]));
    assert_eq!((m["format"].as_str(), m["frames"].as_u64()), (Some("idr-npz"), Some(4)));
    assert_eq!((m["has_normals"].as_bool(), m["has_depth"].as_bool()), (Some(true), Some(true)));
}

#[test]
fn synth_object_photographs_a_given_mesh() {
    let dir = tempfile::tempdir().unwrap();
    // A tetrahedron, z up in the file.
    let obj = dir.path().join("tetra.obj");
    std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n").unwrap();
    let out = dir.path().join("tetra");
    let args = ["--views", "3", "--width", "32", "--height", "24", "--up", "z", "--size", "0.4"];
    let o = nerfprior(
        &[&["synth", "object", "--out", out.to_str().unwrap(), "--mesh", obj.to_str().unwrap()][..], &args].concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let info: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("scene.json")).unwrap()).unwrap();
    assert_eq!(info["object"]["up"], "z");
    assert_eq!(info["object"]["size"], 0.4);
    assert_eq!(info["label_face_counts"]["object"], 4);
    let v = json(&nerfprior(&["inspect", out.to_str().unwrap(), "--json"]));
    assert_eq!((v["frames"].as_u64(), v["kind"].as_str()), (Some(3), Some("object")));

    // Bad meshes and misuse are errors naming the problem, and write nothing.
    let bad = dir.path().join("empty.obj");
    std::fs::write(&bad, "# nothing\n").unwrap();
    let out2 = dir.path().join("never");
    let o = nerfprior(&["synth", "object", "--out", out2.to_str().unwrap(), "--mesh", bad.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("empty.obj") && stderr(&o).contains("no faces"), "{}", stderr(&o));
    let o = nerfprior(&["synth", "room", "--out", out2.to_str().unwrap(), "--mesh", obj.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("object scene"), "{}", stderr(&o));
    let o =
        nerfprior(&["synth", "object", "--out", out2.to_str().unwrap(), "--mesh", obj.to_str().unwrap(), "--up", "w"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    for elevation in ["30,10", "0,90", "abc", "10"] {
        let o = nerfprior(&["synth", "object", "--out", out2.to_str().unwrap(), "--elevation", elevation]);
        assert_eq!(o.status.code(), Some(2), "{elevation}: {}", stderr(&o));
        assert!(stderr(&o).contains("--elevation") && stderr(&o).contains("LOW,HIGH"), "{}", stderr(&o));
    }
    let o = nerfprior(&["synth", "room", "--out", out2.to_str().unwrap(), "--elevation", "5,30"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(!out2.exists());
    // The elevation asked for is recorded with the scene.
    let low = dir.path().join("low");
    let o = nerfprior(
        &[&["synth", "object", "--out", low.to_str().unwrap(), "--elevation", "5,30"][..], &args[..6]].concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let info: serde_json::Value = serde_json::from_slice(&std::fs::read(low.join("scene.json")).unwrap()).unwrap();
    assert_eq!(info["camera_elevation_deg"], serde_json::json!([5.0, 30.0]));
}

#[test]
fn synth_into_an_unwritable_place_fails_cleanly() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a-file");
    std::fs::write(&file, "x").unwrap();
    let out = file.join("scene");
    let o = synth(&out, "object", 2, 16, 12);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("a-file"), "{}", stderr(&o));
    let left: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(left.len(), 1, "nothing but the original file is left behind");
}

#[test]
fn bench_engine_json_has_the_documented_keys() {
    let v = json(&nerfprior(&["bench", "engine", "--threads", "1", "--scale", "0.01", "--json"]));
    let r = &v["results"][0];
    assert_eq!(r["threads"], 1);
    for key in [
        "sdf_field_samples_per_s",
        "neus_mlp_samples_per_s",
        "tensorf_samples_per_s",
        "mlp_vs_gemm_ratio",
        "hashgrid_vs_gather_ratio",
    ] {
        assert!(r[key].as_f64().is_some_and(|x| x > 0.0 && x.is_finite()), "{key}: {}", r[key]);
    }
}

#[test]
fn eval_prints_and_writes_the_documented_keys() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("room");
    let o = synth(&out, "room", 6, 48, 36);
    assert!(o.status.success(), "{}", stderr(&o));
    let gt = out.join("mesh_gt.ply");
    let json_path = dir.path().join("m.json");
    let args = ["eval", "--mesh", gt.to_str().unwrap(), "--gt", gt.to_str().unwrap(), "--scene", out.to_str().unwrap()];
    let mut with_json = args.to_vec();
    with_json.extend(["--protocol", "replica", "--json", "--out", json_path.to_str().unwrap()]);
    let v = json(&nerfprior(&with_json));
    for key in eval::metrics::REQUIRED_KEYS {
        assert!(!v[key].is_null(), "missing {key}: {v}");
    }
    assert!(v["fscore"].as_f64().unwrap() > 0.999);
    let written: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json_path).unwrap()).unwrap();
    assert_eq!(written, v);
    let mut bad = args.to_vec();
    bad.extend(["--protocol", "no-such-protocol"]);
    let o = nerfprior(&bad);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("no-such-protocol"), "{}", stderr(&o));
}

#[test]
fn prior_resumes_after_a_kill_and_writes_its_run_folder() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("room");
    let o = synth(&scene, "room", 9, 32, 24);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = dir.path().join("prior");
    let args = [
        "prior",
        scene.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--iters",
        "60",
        "--batch",
        "256",
        "--checkpoint-every",
        "5",
    ];
    // Start a run, kill it once it has written a checkpoint.
    let mut child =
        Command::new(env!("CARGO_BIN_EXE_nerfprior")).args(args).stderr(std::process::Stdio::null()).spawn().unwrap();
    let ckpt = out.join("checkpoint.safetensors");
    let start = std::time::Instant::now();
    while !ckpt.is_file() && start.elapsed().as_secs() < 120 {
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(ckpt.is_file(), "a checkpoint was written before the kill");
    // The same command with --resume continues from it and finishes.
    let mut resumed = args.to_vec();
    resumed.push("--resume");
    let o = nerfprior(&resumed);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("resumed from"), "{}", stderr(&o));
    for f in [
        "prior.safetensors",
        "checkpoint.safetensors",
        "config.toml",
        "metrics.json",
        "log.jsonl",
        "renders/0000_rgb.png",
        "renders/0000_depth.png",
    ] {
        assert!(out.join(f).is_file(), "missing {f}");
    }
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    for key in ["heldout_psnr", "heldout_ssim", "iterations", "train_seconds", "rays_per_s"] {
        assert!(!m[key].is_null(), "missing {key}: {m}");
    }
    // The scene has metric depth, so the key is there (null while no pixel is opaque enough
    // to have a rendered depth, as after these few iterations).
    assert!(m.get("depth_median_abs_error").is_some(), "{m}");
    assert_eq!(m["iterations"], 60);
    // The prior belongs to its capture: surface and survey refuse it for another one.
    let other = dir.path().join("other");
    let o = nerfprior(&[
        "synth",
        "room",
        "--out",
        other.to_str().unwrap(),
        "--views",
        "9",
        "--width",
        "32",
        "--height",
        "24",
        "--seed",
        "5",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let surface_out = dir.path().join("surface-other");
    for args in [
        vec![
            "surface",
            other.to_str().unwrap(),
            "--prior",
            out.to_str().unwrap(),
            "--out",
            surface_out.to_str().unwrap(),
        ],
        vec!["survey", other.to_str().unwrap(), "--prior", out.to_str().unwrap()],
    ] {
        let o = nerfprior(&args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains("another capture") && stderr(&o).contains("prior"), "{args:?}: {}", stderr(&o));
    }
    assert!(!surface_out.join("metrics.json").exists());
    // A refused run into the finished folder leaves it as it was (its config.toml still
    // describes prior.safetensors), and a file given as the output folder is named as such.
    let config_before = std::fs::read_to_string(out.join("config.toml")).unwrap();
    let o = nerfprior(&["prior", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--iters", "0"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--iters") && stderr(&o).contains("at least 1"), "{}", stderr(&o));
    assert_eq!(std::fs::read_to_string(out.join("config.toml")).unwrap(), config_before);
    let file = out.join("metrics.json");
    let o = nerfprior(&["prior", scene.to_str().unwrap(), "--out", file.to_str().unwrap(), "--iters", "1"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("metrics.json") && stderr(&o).contains("not a folder"), "{}", stderr(&o));
    // A downscale larger than the images is refused, naming an image, not a panic.
    let o = nerfprior(&["inspect", scene.to_str().unwrap(), "--downscale", "100"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains(".png") && stderr(&o).contains("use at most 24"), "{}", stderr(&o));
}

#[test]
fn surface_mesh_and_view_run_and_reject_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("room");
    assert!(synth(&data, "room", 4, 40, 30).status.success());
    let run = dir.path().join("surf");
    let o = nerfprior(&[
        "surface",
        data.to_str().unwrap(),
        "--out",
        run.to_str().unwrap(),
        "--iters",
        "15",
        "--batch",
        "128",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("metrics.json")).unwrap()).unwrap();
    for k in ["heldout_psnr", "iterations", "train_seconds", "rays_per_s", "final_terms"] {
        assert!(!m[k].is_null(), "metrics.json lacks {k}");
    }
    assert!(run.join("mesh.ply").is_file() && run.join("model.safetensors").is_file());
    let out = run.join("m32.ply");
    let o = nerfprior(&["mesh", run.to_str().unwrap(), "--res", "32", "--colors", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(out.is_file());
    let full = geom::read_mesh(&out).unwrap();
    // The same mesh as OBJ (read back) and binary glTF, cropped to half the box and
    // simplified to a face budget; an extension no writer knows is refused before meshing.
    let b = full.bounds();
    let (lo, hi) = (b.min, b.center());
    let crop = format!("{},{},{},{},{},{}", lo.x, lo.y, lo.z, hi.x, hi.y, hi.z);
    let obj = run.join("half.obj");
    let o = nerfprior(&[
        "mesh",
        run.to_str().unwrap(),
        "--res",
        "32",
        "--colors",
        "--crop",
        &crop,
        "--out",
        obj.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let half = geom::read_mesh(&obj).unwrap();
    assert!(!half.faces.is_empty() && half.faces.len() < full.faces.len());
    assert!(half.colors.is_some());
    let glb = run.join("small.glb");
    let budget = (full.faces.len() / 4).to_string();
    let o = nerfprior(&[
        "mesh",
        run.to_str().unwrap(),
        "--res",
        "32",
        "--max-faces",
        &budget,
        "--out",
        glb.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(&std::fs::read(&glb).unwrap()[..4], b"glTF");
    // A standard reader (assimp, where installed; CI installs it) opens the .glb and the
    // .obj with the vertex count and colours of the mesh written.
    let coloured = run.join("coloured.glb");
    let o = nerfprior(&["mesh", run.to_str().unwrap(), "--res", "32", "--colors", "--out", coloured.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    if Command::new("assimp").arg("version").output().is_ok() {
        for (file, colours) in [(&coloured, true), (&obj, false)] {
            let back = run.join(format!("{}.assimp.ply", file.file_name().unwrap().to_str().unwrap()));
            let o = Command::new("assimp").arg("export").arg(file).arg(&back).output().unwrap();
            assert!(o.status.success(), "assimp export {}: {}", file.display(), String::from_utf8_lossy(&o.stdout));
            let read = geom::read_mesh(&back).unwrap();
            let ours = if colours { &full } else { &half };
            assert_eq!(read.faces.len(), ours.faces.len(), "{}", file.display());
            // assimp's OBJ importer gives each face corner its own vertex: count positions.
            let distinct = |m: &geom::TriMesh| {
                m.vertices.iter().map(|v| v.map(f32::to_bits)).collect::<std::collections::HashSet<_>>().len()
            };
            assert_eq!(distinct(&read), distinct(ours), "{}", file.display());
            if colours {
                assert_eq!(read.vertices.len(), ours.vertices.len(), "{}", file.display());
            }
            if colours {
                assert_eq!(read.colors, ours.colors, "{}", file.display());
            }
        }
    } else {
        eprintln!("skipping the standard reader: assimp is not installed (apt-get install assimp-utils)");
    }
    let o = nerfprior(&["mesh", run.to_str().unwrap(), "--res", "32", "--out", run.join("m.stl").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("m.stl") && stderr(&o).contains(".glb"), "{}", stderr(&o));
    let o = nerfprior(&["mesh", run.to_str().unwrap(), "--crop", "1,2,3"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("six finite numbers"), "{}", stderr(&o));
    let views = dir.path().join("views");
    let o = nerfprior(&[
        "view",
        run.join("mesh.ply").to_str().unwrap(),
        "--scene",
        data.to_str().unwrap(),
        "--frames",
        "0",
        "--out",
        views.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(views.join("0000_mesh.png").is_file());
    // Coloured by the distance to the ground truth; a missing reference or a zero scale is
    // an error naming it.
    let gt = data.join("mesh_gt.ply");
    let errs = dir.path().join("errors");
    let view_args = |gt: &str, scale: &str| {
        let mesh = run.join("mesh.ply");
        let args = [mesh.to_str().unwrap(), "--scene", data.to_str().unwrap(), "--frames", "0", "--out"];
        let mut v: Vec<String> = std::iter::once("view").chain(args).map(String::from).collect();
        v.extend([errs.to_str().unwrap(), "--error-to", gt, "--error-scale", scale].map(String::from));
        v
    };
    let run_view = |args: Vec<String>| nerfprior(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let o = run_view(view_args(gt.to_str().unwrap(), "0.05"));
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(String::from_utf8_lossy(&o.stdout).contains("red in front"));
    assert!(errs.join("0000_mesh.png").is_file());
    let o = run_view(view_args(dir.path().join("no-gt.ply").to_str().unwrap(), "0.05"));
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("no-gt.ply") && !stderr(&o).contains("panicked"), "{}", stderr(&o));
    let o = run_view(view_args(gt.to_str().unwrap(), "0"));
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--error-scale"), "{}", stderr(&o));
    // Bad input: a grid too coarse to mesh, a missing run folder and a missing prior are
    // errors naming what is wrong.
    let o = nerfprior(&["mesh", run.to_str().unwrap(), "--res", "0"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--res 0"), "{}", stderr(&o));
    let missing = dir.path().join("no-run");
    let o = nerfprior(&["mesh", missing.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("no-run") && !stderr(&o).contains("panicked"), "{}", stderr(&o));
    let o = nerfprior(&[
        "surface",
        data.to_str().unwrap(),
        "--prior",
        missing.to_str().unwrap(),
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("no-run") && !stderr(&o).contains("panicked"), "{}", stderr(&o));
}

#[test]
fn reconstruct_resumes_after_a_kill_and_writes_metrics_and_report() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("room");
    assert!(synth(&data, "room", 9, 40, 30).status.success());
    let out = dir.path().join("run");
    let gt = data.join("mesh_gt.ply");
    let args = [
        "reconstruct",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--gt",
        gt.to_str().unwrap(),
        "--prior-iters",
        "80",
        "--surface-iters",
        "300",
        "--mesh-res",
        "48",
    ];
    // Kill it once the prior has finished and the surface has started.
    let mut child =
        Command::new(env!("CARGO_BIN_EXE_nerfprior")).args(args).stderr(std::process::Stdio::null()).spawn().unwrap();
    let prior_done = out.join("prior/metrics.json");
    let start = std::time::Instant::now();
    while !prior_done.is_file() && start.elapsed().as_secs() < 300 {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.kill().ok();
    child.wait().unwrap();
    assert!(prior_done.is_file(), "the prior finished before the kill");
    assert!(!out.join("metrics.json").exists(), "killed before the end");
    // The same command again: the prior is not trained again, the rest finishes.
    let o = nerfprior(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("prior: finished output found"), "{}", stderr(&o));
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(m["prior"]["iterations"], 80);
    assert_eq!(m["status"], serde_json::json!({ "prior": "ok", "surface": "ok", "evaluation": "ok" }), "{m}");
    assert_eq!(m["surface"]["iterations"], 300);
    for k in ["fscore", "chamfer", "normal_consistency", "objects_fscore"] {
        assert!(m["evaluation"][k].is_number(), "evaluation lacks {k}: {m}");
    }
    assert!(out.join("surface/mesh.ply").is_file());
    // The prior's survey and what it changed in the surface preset (perhaps nothing).
    let cov = m["survey"]["coverage"].as_f64().unwrap();
    assert!((0.0..=1.0).contains(&cov) && m["survey"]["rays"] == 4096, "{m}");
    assert!(m["surface_adapted"].is_array(), "{m}");
    let sv = nerfprior(&["survey", data.to_str().unwrap(), "--prior", out.join("prior").to_str().unwrap(), "--json"]);
    assert!(sv.status.success(), "{}", stderr(&sv));
    let s: serde_json::Value = serde_json::from_slice(&sv.stdout).unwrap();
    assert_eq!(s["coverage"], m["survey"]["coverage"], "the same rays as reconstruct's survey");
    assert_eq!(s["at_faces"], m["survey"]["at_faces"], "the same rays as reconstruct's survey");
    assert!((0.0..=1.0).contains(&s["at_faces"].as_f64().unwrap()), "{s}");
    let bad = nerfprior(&["survey", data.to_str().unwrap(), "--prior", data.to_str().unwrap()]);
    assert_eq!(bad.status.code(), Some(1));
    assert!(stderr(&bad).contains("prior.safetensors") && !stderr(&bad).contains("panicked"), "{}", stderr(&bad));
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    assert!(html.contains("id=\"mesh-data\"") && html.contains("data-key=\"evaluation.fscore\""));
    assert!(String::from_utf8_lossy(&o.stdout).contains("report.html"));
    // Normal maps of the mesh from the held-out cameras, and with the ground truth its
    // error, one of each per view, for the report.
    let views = |suffix: &str| {
        std::fs::read_dir(out.join("surface/renders"))
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().ends_with(suffix))
            .count()
    };
    assert!(views("_normals.png") > 0);
    assert_eq!(views("_error.png"), views("_normals.png"));
    assert!(html.contains("mesh error"));
    // `report` rebuilds the page; a bad quality is a usage error naming the value, the flag
    // and the qualities there are.
    let o = nerfprior(&["report", out.to_str().unwrap(), "--scene", data.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = nerfprior(&["reconstruct", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--quality", "ultra"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("ultra") && e.contains("--quality"), "{e}");
    assert!(["fast", "balanced", "best"].iter().all(|q| e.contains(q)), "{e}");
}

/// A stage whose result is useless stops the run: a prior trained too briefly to learn the
/// images fails its check with the cause and what to try, exit 1; `metrics.json` records
/// each stage's verdict and the report is written with the failure first.
#[test]
fn a_prior_that_learned_nothing_stops_the_run_and_the_report_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("room");
    assert!(synth(&data, "room", 9, 40, 30).status.success());
    let out = dir.path().join("run");
    let o = nerfprior(&["reconstruct", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--prior-iters", "20"]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("prior:") && e.contains("has not learned the images") && e.contains("--prior-iters"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("metrics.json")).unwrap()).unwrap();
    assert!(m["status"]["prior"].as_str().unwrap().starts_with("failed: "), "{m}");
    assert_eq!(
        (m["status"]["surface"].as_str(), m["status"]["evaluation"].as_str()),
        (Some("not run"), Some("not run"))
    );
    assert!(!out.join("surface").exists(), "the surface is not trained on a useless prior");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();
    let (failure, headline) = (html.find("id=\"failure\"").unwrap(), html.find("id=\"headline\"").unwrap());
    assert!(failure < headline && html.contains("has not learned the images"), "the failure comes first");
}

/// The flags that choose from a fixed set refuse anything else as a usage error (exit 2)
/// naming the value, the flag and the values it takes, before reading the data or
/// writing anything; the values it takes get past the parser.
#[test]
fn fixed_sets_refuse_other_values_as_usage_errors() {
    let dir = tempfile::tempdir().unwrap();
    let (data, out) = (dir.path().join("no-data"), dir.path().join("out"));
    let (data, out) = (data.to_str().unwrap(), out.to_str().unwrap());
    let presets = &["indoor", "object"][..];
    let qualities = &["fast", "balanced", "best"][..];
    for (args, flag, values) in [
        (vec!["prior", data, "--out", out, "--preset", "outdoor"], "--preset", presets),
        (vec!["surface", data, "--out", out, "--preset", "Indoor"], "--preset", presets),
        (vec!["surface", data, "--out", out, "--field", "mlp"], "--field", &["grid", "neus-mlp"][..]),
        (vec!["ablate", data, "--out", out, "--preset", "room"], "--preset", presets),
        (vec!["reconstruct", data, "--out", out, "--preset", "scene"], "--preset", presets),
        (vec!["reconstruct", data, "--out", out, "--quality", "ultra"], "--quality", qualities),
        (vec!["demo", "--out", out, "--quality", "draft"], "--quality", qualities),
        (vec!["visibility-check", data, "--prior", data, "--sources", "all"], "--sources", &["nearest", "random"][..]),
    ] {
        let o = nerfprior(&args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert!(e.contains(args[args.len() - 1]) && e.contains(flag), "{args:?}: {e}");
        assert!(values.iter().all(|v| e.contains(v)), "{args:?}: {e}");
    }
    assert!(!Path::new(out).exists(), "a usage error writes nothing");
    // Accepted: the run gets as far as the missing dataset, an error naming it.
    for args in [
        vec!["prior", data, "--out", out, "--preset", "object"],
        vec!["surface", data, "--out", out, "--preset", "indoor", "--field", "neus-mlp"],
        vec!["reconstruct", data, "--out", out, "--preset", "object", "--quality", "balanced"],
        vec!["visibility-check", data, "--prior", data, "--sources", "nearest"],
    ] {
        let o = nerfprior(&args);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains("no-data"), "{args:?}: {}", stderr(&o));
    }
}

/// The cue flags end to end: `--mono` on the MonoSDF copy of a built-in room (relative
/// depth and normals from `_depth.npy` / `_normal.npy`) and `--sensor-depth` on the room
/// itself (metric depth for the prior and the surface); each term shows in the logs.
#[test]
fn reconstruct_uses_the_cues_it_is_given() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("room");
    assert!(synth(&data, "room", 9, 40, 30).status.success());
    let last_line = |p: std::path::PathBuf| -> serde_json::Value {
        let text = std::fs::read_to_string(&p).unwrap();
        serde_json::from_str(text.lines().last().unwrap()).unwrap()
    };
    let small = ["--prior-iters", "80", "--surface-iters", "30", "--mesh-res", "32"];
    let mono_out = dir.path().join("mono");
    let monosdf = data.join("monosdf");
    let mut args = vec!["reconstruct", monosdf.to_str().unwrap(), "--out", mono_out.to_str().unwrap(), "--mono"];
    args.extend(small);
    let o = nerfprior(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let l = last_line(mono_out.join("surface/log.jsonl"));
    assert!(l["mono_rays"].as_u64().unwrap() > 0 && l["mono_normal"].as_f64().unwrap() > 0.0, "{l}");
    let depth_out = dir.path().join("depth");
    let mut args = vec!["reconstruct", data.to_str().unwrap(), "--out", depth_out.to_str().unwrap(), "--sensor-depth"];
    args.extend(small);
    let o = nerfprior(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let l = last_line(depth_out.join("prior/log.jsonl"));
    assert!(l["depth_rays"].as_u64().unwrap() > 0 && l["depth"].as_f64().unwrap() > 0.0, "{l}");
    let l = last_line(depth_out.join("surface/log.jsonl"));
    assert!(l["sensor_depth_rays"].as_u64().unwrap() > 0, "{l}");
}

#[test]
fn ablate_prints_every_row_as_json() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("room");
    assert!(synth(&data, "room", 9, 40, 30).status.success());
    // A tiny surface configuration for every row: few iterations, coarse mesh; both
    // contributions from early on so that they run.
    let mut cfg = surface::SurfaceConfig::preset(surface::Preset::Indoor);
    cfg.iterations = 24;
    cfg.batch_rays = 128;
    cfg.sections = 24;
    cfg.mesh_resolution = 40;
    cfg.multiview.from = 0.5;
    cfg.multiview.rays = 32;
    cfg.depth.from = 0.5;
    cfg.depth.patches = 8;
    let cfg_path = dir.path().join("surface.toml");
    std::fs::write(&cfg_path, cfg.to_toml()).unwrap();
    let out = dir.path().join("ablation");
    let o = nerfprior(&[
        "ablate",
        data.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--config",
        cfg_path.to_str().unwrap(),
        "--prior-iters",
        "150",
        // The replica protocol (frustum culling, 200 k samples) keeps seven evaluations short.
        "--protocol",
        "replica",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v = json(&o);
    let rows = v["rows"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["row"].as_str().unwrap()).collect();
    assert_eq!(names, ["base", "base+mv+depth", "prior", "base+prior", "base+prior+mv", "full-no-eikonal", "full"]);
    for r in rows {
        for k in ["chamfer", "normal_consistency", "fscore", "fscore_2cm", "objects_fscore"] {
            assert!(r[k].is_number(), "{}: {k} missing in {r}", r["row"]);
        }
    }
    assert!(out.join("ablation.json").is_file());
    let o = nerfprior(&["ablate", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--rows", "nope"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("nope"), "{}", stderr(&o));
}

#[test]
fn tsdf_fuses_metric_depth_and_refuses_a_scene_without_it() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("room");
    assert!(synth(&scene, "room", 8, 64, 48).status.success());
    let out = dir.path().join("tsdf.ply");
    let o = nerfprior(&["tsdf", scene.to_str().unwrap(), "--out", out.to_str().unwrap(), "--voxel", "0.05"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = geom::ply::read(&out).unwrap();
    assert!(m.faces.len() > 500, "{} faces", m.faces.len());
    // Vertices lie inside the room's 5 × 4 × 2.6 m box.
    let b = m.bounds();
    assert!(b.min.x > -0.1 && b.max.x < 5.1 && b.max.z < 2.7, "{b:?}");
    // Without depth maps: a clear error, no file.
    let tj = scene.join("transforms.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&tj).unwrap()).unwrap();
    for f in v["frames"].as_array_mut().unwrap() {
        f.as_object_mut().unwrap().remove("depth_path");
    }
    std::fs::write(&tj, serde_json::to_string(&v).unwrap()).unwrap();
    let out2 = dir.path().join("none.ply");
    let o = nerfprior(&["tsdf", tj.to_str().unwrap(), "--out", out2.to_str().unwrap()]);
    assert!(!o.status.success() && !out2.exists());
    assert!(stderr(&o).contains("no frame has a metric depth"), "{}", stderr(&o));
}

// ---- Hostile input: each case refused before any work, naming the file or flag. ----

/// An ASCII PLY holding one triangle with its corners at `scale` along each axis.
fn triangle_ply(path: &Path, scale: &str) {
    let text = format!(
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
         element face 1\nproperty list uchar int vertex_indices\nend_header\n\
         {scale} 0 0\n0 {scale} 0\n0 0 {scale}\n3 0 1 2\n"
    );
    std::fs::write(path, text).unwrap();
}

/// `nerfprior synth room` at the tiny size (12 views of 64 × 48).
fn tiny_room(dir: &Path) -> PathBuf {
    let out = dir.join("tiny");
    let o = synth(&out, "room", 12, 64, 48);
    assert!(o.status.success(), "{}", stderr(&o));
    out
}

fn assert_refused(o: &Output, code: i32, needles: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(code), "{e}");
    assert!(!e.contains("panicked"), "{e}");
    for n in needles {
        assert!(e.contains(n), "the message should say '{n}': {e}");
    }
}

#[test]
fn eval_refuses_a_ground_truth_at_absurd_coordinates() {
    let dir = tempfile::tempdir().unwrap();
    let pred = dir.path().join("pred.ply");
    triangle_ply(&pred, "1");
    for scale in ["1e20", "1e30"] {
        let gt = dir.path().join(format!("gt-{scale}.ply"));
        triangle_ply(&gt, scale);
        let out = dir.path().join("m.json");
        let args = ["eval", "--mesh", pred.to_str().unwrap(), "--gt", gt.to_str().unwrap(), "--protocol", "dtu-like"];
        let o = nerfprior(&[&args[..], &["--out", out.to_str().unwrap()]].concat());
        assert_refused(&o, 1, &[&format!("gt-{scale}.ply"), "beyond"]);
        assert!(!out.exists(), "nothing written");
    }
}

/// A surface run of a few steps on the tiny room, for the commands that read one.
fn tiny_surface(dir: &Path, data: &Path) -> PathBuf {
    let run = dir.join("surf");
    let o = nerfprior(&["surface", data.to_str().unwrap(), "--out", run.to_str().unwrap(), "--iters", "5"]);
    assert!(o.status.success(), "{}", stderr(&o));
    run
}

#[test]
fn mesh_refuses_a_resolution_beyond_the_memory_budget() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_room(dir.path());
    let run = tiny_surface(dir.path(), &data);
    let out = dir.path().join("big.ply");
    let start = std::time::Instant::now();
    let o = nerfprior(&["mesh", run.to_str().unwrap(), "--res", "100000", "--out", out.to_str().unwrap()]);
    assert_refused(&o, 1, &["--res 100000", "would need", "memory budget of", "NERFPRIOR_MEMORY_BUDGET"]);
    assert!(start.elapsed().as_secs() < 60, "refused before the work");
    assert!(!out.exists());
    // The budget comes from the environment where it is set; a bad value is named.
    let with_budget = |budget: &str| {
        Command::new(env!("CARGO_BIN_EXE_nerfprior"))
            .args(["mesh", run.to_str().unwrap(), "--res", "200", "--out", out.to_str().unwrap()])
            .env("NERFPRIOR_MEMORY_BUDGET", budget)
            .output()
            .unwrap()
    };
    assert_refused(&with_budget("1M"), 1, &["--res 200", "1.0 MiB (set by NERFPRIOR_MEMORY_BUDGET)"]);
    assert_refused(&with_budget("plenty"), 1, &["NERFPRIOR_MEMORY_BUDGET=plenty"]);
    assert!(!out.exists());
    let o = with_budget("4G");
    assert!(o.status.success() && out.is_file(), "{}", stderr(&o));
}

/// `nerfprior ARGS` with the memory budget set, so a limit does not depend on the machine.
fn nerfprior_with_budget(args: &[&str], budget: &str) -> Output {
    Command::new(env!("CARGO_BIN_EXE_nerfprior"))
        .args(args)
        .env("NERFPRIOR_MEMORY_BUDGET", budget)
        .output()
        .expect("running nerfprior")
}

#[test]
fn survey_refuses_more_rays_than_the_memory_budget_holds() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let o = nerfprior_with_budget(&["survey", d, "--prior", d, "--rays", "1000000000"], "8G");
    assert_refused(&o, 1, &["--rays 1000000000", "would need 59.6 GiB", "budget of 8.0 GiB"]);
}

#[test]
fn synth_refuses_empty_and_oversized_scenes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("scene");
    let o = out.to_str().unwrap();
    for (args, needles) in [
        (vec!["--views", "0"], vec!["--views 0", "at least one view"]),
        (vec!["--width", "0"], vec!["--width 0", "at least one pixel"]),
        (vec!["--height", "0"], vec!["--height 0", "at least one pixel"]),
        (vec!["--width", "100000", "--height", "100000"], vec!["--width 100000 --height 100000", "would need"]),
        (vec!["--views", "1", "--width", "70000", "--height", "2"], vec!["--width 70000", "at most 65535"]),
    ] {
        let o = nerfprior_with_budget(&[&["synth", "room", "--out", o][..], &args].concat(), "8G");
        assert_refused(&o, 1, &needles);
        assert!(!out.exists(), "{args:?}: nothing written");
    }
}

#[test]
fn bench_refuses_zero_threads_and_scales_that_are_not_positive() {
    for (args, needle) in [
        (vec!["--threads", "0"], "--threads 0"),
        (vec!["--threads", "100000"], "--threads 100000"),
        (vec!["--scale", "0"], "--scale 0"),
        (vec!["--scale=-1"], "--scale -1"),
        (vec!["--scale", "NaN"], "--scale NaN"),
        (vec!["--scale", "inf"], "--scale inf"),
        (vec!["--scale", "1e6"], "would need"),
    ] {
        let o = nerfprior_with_budget(&[&["bench", "engine", "--json"][..], &args].concat(), "8G");
        assert_refused(&o, 1, &[needle]);
        assert!(o.stdout.is_empty(), "{args:?}: nothing measured");
    }
}

#[test]
fn inspect_refuses_a_decompression_bomb_in_cameras_npz() {
    use std::io::Write;
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_room(dir.path());
    let npz = data.join("monosdf/cameras.npz");
    let arrays = data::npy::read_npz(&npz).unwrap();
    // The same arrays, deflated, with 256 MiB of zeros after world_mat_0's matrix: a
    // file of a few hundred kilobytes that inflates to a quarter of a gigabyte.
    let mut cursor = std::io::Cursor::new(Vec::new());
    let mut zip = zip::ZipWriter::new(&mut cursor);
    let opts = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for (name, a) in &arrays {
        zip.start_file(format!("{name}.npy"), opts).unwrap();
        zip.write_all(&data::npy::to_npy_bytes(a)).unwrap();
        if name == "world_mat_0" {
            let zeros = vec![0u8; 1 << 20];
            (0..256).for_each(|_| zip.write_all(&zeros).unwrap());
        }
    }
    zip.finish().unwrap();
    std::fs::write(&npz, cursor.into_inner()).unwrap();
    assert!(std::fs::metadata(&npz).unwrap().len() < 4 << 20);
    let o = nerfprior(&["inspect", data.join("monosdf").to_str().unwrap()]);
    assert_refused(&o, 1, &["cameras.npz", "world_mat_0.npy", "header describes"]);
    // Within a budget smaller than what the entry declares, the budget refuses it first.
    let o = nerfprior_with_budget(&["inspect", data.join("monosdf").to_str().unwrap()], "64M");
    assert_refused(&o, 1, &["cameras.npz", "world_mat_0.npy", "would need 256.0 MiB", "64.0 MiB"]);
}

/// `--downscale 3` on 64 × 48 images bins the 63 × 48 pixels of whole blocks from the
/// top-left corner: the intrinsics scale by exactly 1/3 (they were scaled by the size
/// ratios 21/64 and 16/48: fx 14.996 and fy 15.234 where both are 15.234, cx 10.5 where
/// 32/3 is right).
#[test]
fn downscale_by_a_factor_that_does_not_divide_the_size_scales_the_intrinsics_by_it() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_room(dir.path());
    let full = json(&nerfprior(&["inspect", data.to_str().unwrap(), "--json"]));
    let third = json(&nerfprior(&["inspect", data.to_str().unwrap(), "--json", "--downscale", "3"]));
    let (k, k3) = (&full["intrinsics"], &third["intrinsics"]);
    let get = |k: &serde_json::Value, key: &str| k[key].as_f64().unwrap();
    assert_eq!((get(k, "cx"), get(k, "cy"), get(k, "fx")), (32.0, 24.0, get(k, "fy")));
    assert_eq!((third["width"].as_u64(), third["height"].as_u64()), (Some(21), Some(16)));
    assert_eq!(get(k3, "fx"), get(k, "fx") / 3.0);
    assert_eq!(get(k3, "fy"), get(k, "fy") / 3.0);
    assert_eq!(get(k3, "fx"), get(k3, "fy"));
    assert_eq!(get(k3, "cx"), 32.0 / 3.0);
    assert_eq!(get(k3, "cy"), 8.0);
}

#[test]
fn inspect_warns_about_depth_of_another_size_and_depth_without_a_pixel() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_room(dir.path());
    std::fs::write(data.join("depth/0003.png"), data::image::depth_to_png(32, 24, &vec![2000u16; 32 * 24])).unwrap();
    std::fs::write(data.join("depth/0005.png"), data::image::depth_to_png(64, 48, &vec![0u16; 64 * 48])).unwrap();
    // At the files' sizes, whatever the downscale.
    let v = json(&nerfprior(&["inspect", data.to_str().unwrap(), "--json", "--downscale", "2"]));
    let w = v["warnings"].as_array().unwrap().iter().map(|w| w.as_str().unwrap()).collect::<Vec<_>>().join("\n");
    assert!(w.contains("0003.png: depth map is 32×24 but the image of frame 0003 is 64×48"), "{w}");
    assert!(w.contains("0005.png of frame 0005 has no valid pixel"), "{w}");
    // Training refuses the one of the wrong size, naming it, before any work.
    let out = dir.path().join("prior");
    let o = nerfprior(&["prior", data.to_str().unwrap(), "--out", out.to_str().unwrap(), "--downscale", "2"]);
    assert_refused(&o, 1, &["0003.png", "depth map is 32×24 but the image of frame 0003 is 64×48"]);
    assert!(!out.exists());
}

/// The tiny room's transforms.json, edited.
fn edit_transforms(data: &Path, f: impl FnOnce(&mut serde_json::Value)) {
    let p = data.join("transforms.json");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    f(&mut v);
    std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
}

#[cfg(unix)]
#[test]
fn an_image_path_that_is_a_folder_or_a_link_loop_is_named_as_such() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_room(dir.path());
    std::fs::create_dir(data.join("rgb/folder.png")).unwrap();
    std::os::unix::fs::symlink("loop-b.png", data.join("rgb/loop-a.png")).unwrap();
    std::os::unix::fs::symlink("loop-a.png", data.join("rgb/loop-b.png")).unwrap();
    std::os::unix::fs::symlink("gone.png", data.join("rgb/dangling.png")).unwrap();
    for (file, what) in [
        ("rgb/folder.png", "is a folder, not an image file"),
        ("rgb/loop-a.png", "is a symbolic link in a loop"),
        ("rgb/dangling.png", "gone.png, which does not exist"),
        ("rgb/none.png", "image of frame none not found"),
    ] {
        edit_transforms(&data, |v| v["frames"][3]["file_path"] = file.into());
        let o = nerfprior(&["inspect", data.to_str().unwrap()]);
        assert_refused(&o, 1, &[file, what]);
    }
}

#[test]
fn a_byte_order_mark_before_transforms_json_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_room(dir.path());
    let p = data.join("transforms.json");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(&p, format!("\u{feff}{text}")).unwrap();
    assert_eq!(json(&nerfprior(&["inspect", data.to_str().unwrap(), "--json"]))["frames"], 12);
}

#[test]
fn holding_out_every_frame_is_called_what_it_is() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_room(dir.path());
    let v = json(&nerfprior(&["inspect", data.to_str().unwrap(), "--json", "--holdout-every", "1"]));
    let w = v["warnings"].to_string();
    assert!(w.contains("all 12 frames are held out") && w.contains("--holdout-every 1"), "{w}");
    assert!(!w.contains("test split"), "{w}");
}

#[test]
fn twenty_thousand_duplicate_frames_are_one_warning() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_room(dir.path());
    edit_transforms(&data, |v| {
        let first = v["frames"][0].clone();
        v["frames"] = serde_json::Value::Array(vec![first; 20_000]);
    });
    let o = nerfprior(&["inspect", data.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    let warnings: Vec<&str> = out.lines().filter(|l| l.starts_with("warning")).collect();
    assert_eq!(warnings.len(), 1, "{warnings:?}");
    assert!(warnings[0].contains("19999 frames repeat another") && warnings[0].contains("and 19996 more"), "{out}");
}

#[test]
fn view_refuses_meshes_with_nothing_to_draw() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_room(dir.path());
    let header = |v: usize, f: usize| {
        format!(
            "ply\nformat ascii 1.0\nelement vertex {v}\nproperty float x\nproperty float y\nproperty float z\n\
             element face {f}\nproperty list uchar int vertex_indices\nend_header\n"
        )
    };
    let cases = [
        ("empty.ply", header(0, 0), "no faces"),
        ("faceless.ply", format!("{}0 0 0\n1 0 0\n0 1 0\n", header(3, 0)), "no faces"),
        ("nan.ply", format!("{}nan 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", header(3, 1)), "not finite"),
        ("far.ply", format!("{}1e30 0 0\n0 1e30 0\n0 0 1e30\n3 0 1 2\n", header(3, 1)), "beyond"),
        ("nothing.obj", "# no vertices\n".to_string(), "no faces"),
    ];
    let out = dir.path().join("views");
    for (name, text, what) in cases {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        let o = nerfprior(&[
            "view",
            p.to_str().unwrap(),
            "--scene",
            data.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_refused(&o, 1, &[name, what]);
        // The same as the reference of --error-to.
        let gt = data.join("mesh_gt.ply");
        let args = ["view", gt.to_str().unwrap(), "--scene", data.to_str().unwrap(), "--out", out.to_str().unwrap()];
        let o = nerfprior(&[&args[..], &["--error-to", p.to_str().unwrap()]].concat());
        assert_refused(&o, 1, &[name, what]);
        assert!(!out.exists(), "{name}: nothing written");
    }
    // A frame the scene does not have is refused before any picture is written.
    let gt = data.join("mesh_gt.ply");
    let o = nerfprior(&[
        "view",
        gt.to_str().unwrap(),
        "--scene",
        data.to_str().unwrap(),
        "--frames",
        "0,99",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_refused(&o, 1, &["--frames", "frame 99", "12 frames"]);
    assert!(!out.exists());
}

#[test]
fn report_refuses_a_folder_that_holds_no_run() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_room(dir.path());
    let o = nerfprior(&["report", data.to_str().unwrap()]);
    assert_refused(&o, 1, &["tiny", "not a run folder", "prior/", "surface/"]);
    assert!(!data.join("report.html").exists(), "nothing written into the dataset");
}

/// What `reconstruct` will need is checked before the prior trains: each of these used to
/// train both stages (or the prior fully) and only then fail.
#[test]
fn reconstruct_checks_its_inputs_before_any_training() {
    let dir = tempfile::tempdir().unwrap();
    let data = tiny_room(dir.path());
    let d = data.to_str().unwrap();
    let empty = dir.path().join("empty.ply");
    std::fs::write(
        &empty,
        "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\nproperty float z\n\
         element face 0\nproperty list uchar int vertex_indices\nend_header\n",
    )
    .unwrap();
    let missing = dir.path().join("missing.ply");
    let out = dir.path().join("run");
    let run = out.to_str().unwrap();
    let small = ["--prior-iters", "5", "--surface-iters", "5"];
    for (args, needles) in [
        (vec!["--gt", missing.to_str().unwrap()], vec!["--gt", "missing.ply"]),
        (vec!["--gt", empty.to_str().unwrap()], vec!["--gt", "empty.ply", "no faces"]),
        (vec!["--mesh-res", "0"], vec!["--mesh-res 0", "at least 8"]),
        (vec!["--downscale", "5"], vec!["0000.png", "12×9 at --downscale 5", "11×11", "--downscale 4 or less"]),
    ] {
        let start = std::time::Instant::now();
        let o = nerfprior(&[&["reconstruct", d, "--out", run][..], &small, &args].concat());
        assert_refused(&o, 1, &needles);
        assert!(start.elapsed().as_secs() < 30, "{args:?}: refused before the work");
        assert!(!out.exists(), "{args:?}: nothing trained or written");
    }
    // The prior alone checks the image size too; 1 × 1 images have no downscale to suggest.
    let o = nerfprior(&["prior", d, "--out", run, "--iters", "5", "--downscale", "5"]);
    assert_refused(&o, 1, &["0000.png", "11×11", "--downscale 4 or less"]);
    let dots = dir.path().join("dots");
    assert!(synth(&dots, "room", 3, 1, 1).status.success());
    let o = nerfprior(&["prior", dots.to_str().unwrap(), "--out", run, "--iters", "5"]);
    assert_refused(&o, 1, &["0000.png", "smaller than 11×11"]);
    assert!(!out.exists());
}

/// `bench suite` on two tiny members: the scenes are generated RGB-only, every scene is
/// run and scored, the JSON has the documented keys with the same ones in `mean` and
/// `worst`, and a second call reads the finished results instead of training again.
#[test]
fn bench_suite_runs_every_scene_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("suite");
    let args = [
        "bench",
        "suite",
        "--out",
        out.to_str().unwrap(),
        "--scenes",
        "2",
        "--views",
        "8",
        "--width",
        "40",
        "--height",
        "30",
        "--prior-iters",
        "80",
        "--surface-iters",
        "30",
        "--mesh-res",
        "40",
        "--json",
    ];
    let t = std::time::Instant::now();
    let first = json(&nerfprior(&args));
    let first_seconds = t.elapsed().as_secs_f64();
    let scenes = first["scenes"].as_array().unwrap();
    let names: Vec<&str> = scenes.iter().map(|s| s["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["00-room", "01-point-loop"]);
    let keys = [
        "name",
        "status",
        "fscore",
        "fscore_2cm",
        "objects_fscore",
        "structure_rms",
        "normal_consistency",
        "heldout_psnr",
        "seconds",
    ];
    for s in scenes {
        for k in keys {
            assert!(s.get(k).is_some(), "scene without '{k}': {s}");
        }
        let status = s["status"].as_str().unwrap();
        assert!(status == "ok" || status.starts_with("failed: "), "{status}");
        if status == "ok" {
            let f = s["fscore"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&f), "{s}");
        }
        assert!(out.join("scenes").join(s["name"].as_str().unwrap()).join("gt/mesh_gt.ply").is_file());
    }
    let agg_keys = |v: &serde_json::Value| v.as_object().unwrap().keys().cloned().collect::<Vec<_>>();
    assert_eq!(agg_keys(&first["mean"]), agg_keys(&first["worst"]));
    assert!(agg_keys(&first["mean"]).contains(&"fscore".to_string()));
    // Resumed: the same figures, read from each scene's bench.json.
    let t = std::time::Instant::now();
    let again = json(&nerfprior(&args));
    assert!(same_json(&again, &first), "{again} vs {first}");
    assert!(t.elapsed().as_secs_f64() < 0.5 * first_seconds, "the second call trained again");
    // The table names every scene and the aggregate rows.
    let text = nerfprior(&args[..args.len() - 1]);
    let table = String::from_utf8_lossy(&text.stdout);
    assert!(table.contains("01-point-loop") && table.contains("mean") && table.contains("worst"), "{table}");
}

/// Equal JSON, numbers to within a relative 1e-12 (a figure read back from a file may
/// differ from the one computed in memory in its last bit).
fn same_json(a: &serde_json::Value, b: &serde_json::Value) -> bool {
    use serde_json::Value;
    match (a, b) {
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            (x - y).abs() <= 1e-12 * x.abs().max(y.abs())
        }
        (Value::Array(x), Value::Array(y)) => x.len() == y.len() && x.iter().zip(y).all(|(x, y)| same_json(x, y)),
        (Value::Object(x), Value::Object(y)) => {
            x.len() == y.len() && x.iter().all(|(k, v)| y.get(k).is_some_and(|w| same_json(v, w)))
        }
        _ => a == b,
    }
}
