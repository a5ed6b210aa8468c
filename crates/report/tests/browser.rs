//! The report opened in headless Chromium: the 3D view must draw the mesh (non-blank
//! pixels read back from the WebGL canvas) and the page must show the metrics.
//!
//! Chromium comes from the distribution's packages (`.ci/run` installs it; elsewhere set
//! `NERFPRIOR_CHROMIUM` or put `chromium` on PATH). Without it the test is skipped with a
//! message, except under CI (`CI=true`), where a missing browser is a failure.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn chromium() -> Option<PathBuf> {
    if let Ok(p) = std::env::var("NERFPRIOR_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    for dir in std::env::split_paths(&path) {
        for name in ["chromium", "chromium-browser", "google-chrome", "google-chrome-stable"] {
            let p = dir.join(name);
            if p.is_file() {
                return Some(p);
            }
        }
    }
    None
}

/// A run folder with every part the report reads: metrics, both logs, renders, a mesh.
fn tiny_run(dir: &Path) {
    let metrics = serde_json::json!({
        "prior": {"heldout_psnr": 29.25, "heldout_ssim": 0.861, "iterations": 500, "train_seconds": 201.5},
        "surface": {"heldout_psnr": 27.5, "iterations": 2000, "train_seconds": 210.0, "final_terms": {"rgb": 0.017}},
        "evaluation": {"fscore": 0.4321, "chamfer": 0.0789, "normal_consistency": 0.812, "objects_fscore": 0.3456},
        "survey": {"rays": 4096, "coverage": 0.9375, "rise": 0.0156},
        "surface_adapted": ["inverted start with free space at the cameras"],
        "mesh": "surface/mesh.ply",
    });
    std::fs::write(dir.join("metrics.json"), serde_json::to_string_pretty(&metrics).unwrap()).unwrap();
    for stage in ["prior", "surface"] {
        std::fs::create_dir_all(dir.join(stage).join("renders")).unwrap();
        let log: String = (1..=20)
            .map(|i| {
                format!(
                    "{{\"step\":{},\"loss\":{},\"psnr\":{},\"rgb\":{},\"s\":{}}}\n",
                    i * 10,
                    1.0 / i as f64,
                    15.0 + i as f64,
                    0.5 / i as f64,
                    20 * i
                )
            })
            .collect();
        std::fs::write(dir.join(stage).join("log.jsonl"), log + "{\"step\":210,\"lo").unwrap();
        std::fs::write(dir.join(stage).join("config.toml"), "").unwrap();
        // a line cut by a kill
    }
    let mut img = data::image::Image8::new(32, 24);
    for r in 0..24 {
        for c in 0..32 {
            img.set(c, r, [(c * 8) as u8, (r * 10) as u8, 128]);
        }
    }
    for name in ["prior/renders/0003_gt.png", "prior/renders/0003_rgb.png", "surface/renders/0003_rgb.png"] {
        std::fs::write(dir.join(name), img.to_png()).unwrap();
    }
    // A coloured torus-like blob, big enough to be reduced for the viewer.
    let grid = mesh::Grid::over([-1.0; 3], [1.0; 3], 96);
    let mut m = mesh::extract(&grid, mesh::Options { block: 32, iso: 0.0 }, |p, v| {
        for (o, q) in v.iter_mut().zip(p) {
            let ring = (q[0] * q[0] + q[1] * q[1]).sqrt() - 0.6;
            *o = (ring * ring + q[2] * q[2]).sqrt() - 0.25;
        }
    })
    .unwrap();
    m.colors =
        Some(m.vertices.iter().map(|v| [(128.0 + 120.0 * v[0]) as u8, 90, (128.0 - 120.0 * v[1]) as u8]).collect());
    geom::ply::write(&dir.join("surface/mesh.ply"), &m).unwrap();
}

#[test]
fn report_draws_the_mesh_and_shows_the_metrics_in_chromium() {
    let tmp = tempfile::tempdir().unwrap();
    tiny_run(tmp.path());
    let opts = report::Options { max_faces: 20_000, ..Default::default() };
    let page = report::write(tmp.path(), &opts).unwrap();
    let html = std::fs::read_to_string(&page).unwrap();
    // Self-contained: nothing to fetch.
    for pat in ["src=\"http", "href=\"http", "<link", "src=\"//", "import("] {
        assert!(!html.contains(pat), "the page refers to something outside itself: {pat}");
    }
    assert!(html.contains("data-key=\"evaluation.fscore\""));
    assert!(html.contains("data-key=\"survey.coverage\"") && html.contains("0.9375"), "the prior's survey is shown");
    assert!(html.contains("id=\"surface-adapted\"") && html.contains("inverted start"), "and what it changed");

    let Some(browser) = chromium() else {
        assert!(
            std::env::var("CI").is_err(),
            "CI: chromium is not installed (.ci/run installs the distribution's package)"
        );
        eprintln!(
            "SKIPPED: no chromium on PATH (install the distribution's chromium package or set NERFPRIOR_CHROMIUM)"
        );
        return;
    };
    let profile = tmp.path().join("profile");
    let url = format!("file://{}", page.display());
    let mut child = Command::new(&browser)
        .args([
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--use-angle=swiftshader",
            "--enable-unsafe-swiftshader",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--virtual-time-budget=15000",
            "--dump-dom",
        ])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(&url)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap_or_else(|e| panic!("starting {}: {e}", browser.display()));
    let mut stdout = child.stdout.take().unwrap();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        std::io::Read::read_to_string(&mut stdout, &mut s).map(|_| s)
    });
    let start = Instant::now();
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if start.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("chromium did not finish within 120 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let dom = reader.join().unwrap().unwrap();
    let status =
        dom.split("id=\"viewer-status\"").nth(1).unwrap_or_else(|| panic!("no viewer status in the DOM:\n{dom:.2000}"));
    let nonblank: usize = status
        .split("data-nonblank=\"")
        .nth(1)
        .and_then(|s| s.split('"').next())
        .and_then(|s| s.parse().ok())
        .unwrap_or_else(|| panic!("the viewer did not report drawing: {:.300}", status));
    let text = status.split('>').nth(1).unwrap_or("").split('<').next().unwrap_or("");
    println!("viewer: {text} ({nonblank} pixels)");
    // 800 × 560 canvas; the torus fills a good part of it.
    assert!(nonblank > 800 * 560 / 20, "the 3D view is (nearly) blank: {nonblank} pixels drawn; status: {text}");
    // The viewer read the page's .glb and offers the same bytes for download.
    let link = dom.split("id=\"download\"").nth(1).expect("the download link is in the page");
    let link = &link[..link.find('>').unwrap_or(link.len())];
    assert!(link.contains("href=\"blob:") && !link.contains("hidden"), "the .glb is offered: {link}");
    let row = dom.split("data-key=\"evaluation.fscore\"").nth(1).expect("the F-score row is in the page");
    assert!(row[..200.min(row.len())].contains("0.4321"), "the F-score value is shown: {:.200}", row);
    assert!(dom.contains("prior held-out PSNR <b>29.25 dB</b>"), "headline with the prior's PSNR");
}

#[test]
fn empty_partial_and_missing_run_folders() {
    let tmp = tempfile::tempdir().unwrap();
    // A folder without a run in it is refused and left as it was.
    let err = report::write(tmp.path(), &report::Options::default()).unwrap_err();
    assert!(format!("{err:#}").contains("not a run folder"), "{err:#}");
    assert!(!tmp.path().join("report.html").exists());
    // A run that has only begun (the prior's configuration written) has a page.
    std::fs::create_dir(tmp.path().join("prior")).unwrap();
    std::fs::write(tmp.path().join("prior/config.toml"), "").unwrap();
    let page = report::write(tmp.path(), &report::Options::default()).unwrap();
    let html = std::fs::read_to_string(page).unwrap();
    assert!(html.contains("No mesh yet"));
    let err = report::write(&tmp.path().join("nope"), &report::Options::default()).unwrap_err();
    assert!(format!("{err:#}").contains("not a run folder"), "{err:#}");
}
