use super::*;

/// COLMAP (and ffmpeg for video) is needed by these tests (CI installs both); without
/// them they say so and pass.
fn missing(tool: &str, arg: &str) -> bool {
    let missing = Command::new(tool).arg(arg).stdout(Stdio::null()).stderr(Stdio::null()).status().is_err();
    if missing {
        eprintln!("skipping: {tool} is not installed (apt-get install {tool})");
    }
    missing
}

fn colmap_missing() -> bool {
    missing("colmap", "help")
}

/// Every second of the fox's first 32 photographs (in name order) (`../shared/data/fox`), halved in size,
/// and the fox's own poses; `None` (with a message) when the data is absent.
fn fox_photos(dir: &Path) -> Option<data::Scene> {
    let fox = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/fox");
    if !fox.join("transforms.json").is_file() {
        eprintln!("skipping: {} is absent", fox.display());
        return None;
    }
    std::fs::create_dir_all(dir).unwrap();
    let mut names: Vec<_> = std::fs::read_dir(fox.join("images")).unwrap().map(|e| e.unwrap().file_name()).collect();
    names.sort();
    for name in names.iter().take(32).step_by(2) {
        let img = image::open(fox.join("images").join(name)).unwrap();
        img.resize(img.width() / 2, img.height() / 2, image::imageops::Triangle)
            .to_rgb8()
            .save(dir.join(name))
            .unwrap();
    }
    Some(data::formats::transforms_json::read(&fox.join("transforms.json")).unwrap())
}

/// Quiet, and a COLMAP that hangs on these few small images is stopped after two
/// minutes (and run once more) instead of holding the test run.
/// Three small plain images in `dir/photos`.
fn plain_photos(dir: &Path) -> PathBuf {
    let photos = dir.join("photos");
    std::fs::create_dir_all(&photos).unwrap();
    for i in 0..3 {
        image::RgbImage::from_pixel(16, 16, image::Rgb([i * 80, 40, 200]))
            .save(photos.join(format!("{i}.png")))
            .unwrap();
    }
    photos
}

fn quiet() -> PrepareOptions {
    PrepareOptions { quiet: true, stall: std::time::Duration::from_secs(120), ..PrepareOptions::default() }
}

#[test]
fn the_foxs_photographs_are_posed_as_its_own_poses() {
    if colmap_missing() {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let images = tmp.path().join("photos");
    let Some(truth) = fox_photos(&images) else { return };
    let out = tmp.path().join("prepared");
    let prepared = prepare(&images, &out, &quiet()).unwrap();
    assert_eq!(prepared.video_rate, None);
    assert_eq!(prepared.images, 16);
    assert_eq!(prepared.matcher, Matcher::Exhaustive);
    assert!(prepared.registered >= 14, "{prepared:?}");
    assert!(prepared.sparse_points > 500, "{prepared:?}");
    let scene = data::formats::colmap::read(&out).unwrap();
    let cmp = compare_poses(&scene, &truth, Pairing::ByName).unwrap();
    assert_eq!(cmp.matched, prepared.registered);
    assert!(cmp.median_centre_error < 0.02, "{cmp:?}");
    assert!(cmp.median_rotation_deg < 2.0, "{cmp:?}");
    // Run again: the finished folder is returned as it is.
    let again = prepare(&images, &out, &quiet()).unwrap();
    assert_eq!(again.registered, prepared.registered);
    // A killed mapping stage is run again, and what follows it too.
    std::fs::remove_file(out.join("prepare.json")).unwrap();
    std::fs::remove_file(out.join("work/mapping.done")).unwrap();
    let resumed = prepare(&images, &out, &quiet()).unwrap();
    assert!(resumed.registered >= 14);
    assert!(out.join("work/undistortion.done").is_file());
}

#[test]
fn a_video_is_cut_into_its_sharpest_frames_and_posed() {
    if colmap_missing() || missing("ffmpeg", "-version") {
        return;
    }
    let tmp = tempfile::tempdir().unwrap();
    let images = tmp.path().join("photos");
    let Some(mut truth) = fox_photos(&images) else { return };
    // The video's photographs, in the order it shows them.
    truth.frames.retain(|f| images.join(f.image_path.file_name().unwrap()).is_file());
    truth.frames.sort_by(|a, b| a.image_path.cmp(&b.image_path));
    // 16 photographs shown for a third of a second each: 48 frames at 9 fps, of which
    // one per photograph is kept at --fps 3 (16 frames; the duplicates are alike).
    let video = tmp.path().join("walk.mp4");
    let encoded = Command::new("ffmpeg")
        .args(["-v", "error", "-framerate", "3", "-pattern_type", "glob", "-i"])
        .arg(images.join("*.jpg"))
        .args(["-r", "9", "-c:v", "libx264", "-pix_fmt", "yuv420p", "-crf", "18"])
        .arg(&video)
        .status()
        .unwrap();
    assert!(encoded.success());
    let out = tmp.path().join("prepared");
    let prepared = prepare(&video, &out, &PrepareOptions { fps: 3.0, ..quiet() }).unwrap();
    assert!(prepared.video);
    assert_eq!(prepared.matcher, Matcher::Sequential);
    assert!((15..=17).contains(&prepared.images), "{prepared:?}");
    assert!(prepared.registered >= 13, "{prepared:?}");
    // Each kept frame is paired with the photograph the video showed at its time.
    assert_eq!(prepared.video_rate, Some(9.0));
    let scene = data::formats::colmap::read(&out).unwrap();
    let cmp = compare_poses(&scene, &truth, Pairing::ByTime { rate: 9.0, reference_fps: 3.0 }).unwrap();
    assert_eq!(cmp.matched, prepared.registered);
    assert!(cmp.median_centre_error < 0.02, "{cmp:?}");
    assert!(cmp.median_rotation_deg < 2.0, "{cmp:?}");
    assert!(compare_poses(&scene, &truth, Pairing::ByName).is_err(), "the frames' names are not the photographs'");
}

#[test]
fn inputs_are_checked_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let err = |input: &Path, out: &Path, opts: &PrepareOptions| format!("{:#}", prepare(input, out, opts).unwrap_err());

    let empty = tmp.path().join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let msg = err(&empty, &tmp.path().join("o1"), &quiet());
    assert!(msg.contains("0 image(s) found"), "{msg}");

    let photos = plain_photos(tmp.path());
    std::fs::write(photos.join("3.jpg"), b"not a jpeg").unwrap();
    let msg = err(&photos, &tmp.path().join("o2"), &quiet());
    assert!(msg.contains("3.jpg: not a readable image"), "{msg}");
    std::fs::remove_file(photos.join("3.jpg")).unwrap();

    let no_colmap = PrepareOptions { colmap: "/nonexistent/colmap".into(), ..quiet() };
    let msg = err(&photos, &tmp.path().join("o3"), &no_colmap);
    assert!(msg.contains("COLMAP is not installed") && msg.contains("apt-get install colmap"), "{msg}");

    let busy = tmp.path().join("busy");
    std::fs::create_dir_all(&busy).unwrap();
    std::fs::write(busy.join("notes.txt"), b"mine").unwrap();
    let msg = err(&photos, &busy, &quiet());
    assert!(msg.contains("is not an unfinished prepare folder"), "{msg}");
    assert!(!busy.join("work").exists());

    let msg = err(&photos, &tmp.path().join("o4"), &PrepareOptions { fps: 0.0, ..quiet() });
    assert!(msg.contains("--fps 0"), "{msg}");

    if !colmap_missing() && !missing("ffmpeg", "-version") {
        let text = tmp.path().join("video.mp4");
        std::fs::write(&text, b"this is not a video").unwrap();
        let msg = err(&text, &tmp.path().join("o5"), &quiet());
        assert!(msg.contains("cannot be read as a video"), "{msg}");
    }
}

#[test]
fn photographs_without_overlap_fail_with_what_helps() {
    if colmap_missing() {
        return;
    }
    // Noise images share no features: nothing can be posed.
    let tmp = tempfile::tempdir().unwrap();
    let photos = tmp.path().join("noise");
    std::fs::create_dir_all(&photos).unwrap();
    let mut rng = geom::rng::Rng::from_state(7);
    for i in 0..4 {
        let img = image::RgbImage::from_fn(96, 96, |_, _| {
            let v = (rng.next_f64() * 255.0) as u8;
            image::Rgb([v, v, v])
        });
        img.save(photos.join(format!("{i}.png"))).unwrap();
    }
    let msg = format!("{:#}", prepare(&photos, &tmp.path().join("out"), &quiet()).unwrap_err());
    assert!(msg.contains("what helps"), "{msg}");
    assert!(!tmp.path().join("out/prepare.json").exists());
}

#[cfg(unix)]
#[test]
fn a_silent_colmap_is_stopped_run_again_and_reported() {
    use std::os::unix::fs::PermissionsExt;
    let tmp = tempfile::tempdir().unwrap();
    let photos = plain_photos(tmp.path());
    // A COLMAP that answers `help` and then hangs silently in every command, counting its runs.
    let runs = tmp.path().join("runs");
    let fake = tmp.path().join("colmap");
    std::fs::write(
        &fake,
        format!(
            "#!/bin/sh\n[ \"$1\" = help ] && exit 0\necho \"$1\" >> {}\necho started\nexec sleep 30\n",
            runs.display()
        ),
    )
    .unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let opts = PrepareOptions { colmap: fake, stall: std::time::Duration::from_secs(1), ..quiet() };
    let t = std::time::Instant::now();
    let msg = format!("{:#}", prepare(&photos, &tmp.path().join("out"), &opts).unwrap_err());
    assert!(msg.contains("COLMAP's feature_extractor printed nothing for 1 s and was stopped"), "{msg}");
    assert_eq!(std::fs::read_to_string(&runs).unwrap(), "feature_extractor\nfeature_extractor\n");
    assert!(t.elapsed().as_secs() < 20, "the hung command was not stopped: {:?}", t.elapsed());
    assert!(!tmp.path().join("out/prepare.json").exists());
}

#[test]
fn progress_is_read_from_colmaps_lines() {
    assert_eq!(progress_of("Processed file [12/67]", 67), Some(12));
    assert_eq!(progress_of("Matching block [2/4, 2/4] in 3.2s", 100), Some(37));
    assert_eq!(progress_of("Registering image #38 (12)", 67), Some(12));
    assert_eq!(progress_of("Undistorting image [3/10]", 10), Some(3));
    assert_eq!(progress_of("Elapsed time: 1.8 [minutes]", 10), None);
}

#[test]
fn a_blurred_image_is_less_sharp() {
    let tmp = tempfile::tempdir().unwrap();
    let sharp = image::RgbImage::from_fn(64, 64, |x, y| {
        if (x / 4 + y / 4) % 2 == 0 {
            image::Rgb([255; 3])
        } else {
            image::Rgb([0; 3])
        }
    });
    let blurred = image::imageops::blur(&sharp, 3.0);
    sharp.save(tmp.path().join("sharp.png")).unwrap();
    blurred.save(tmp.path().join("blurred.png")).unwrap();
    let (s, b) =
        (sharpness(&tmp.path().join("sharp.png")).unwrap(), sharpness(&tmp.path().join("blurred.png")).unwrap());
    assert!(b < 0.1 * s, "sharp {s}, blurred {b}");
}
