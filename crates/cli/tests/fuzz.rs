//! Structured fuzzing of every parser of user input: valid files of each format are
//! mutated (bits flipped, bytes replaced, ranges cut, duplicated or inserted, numbers
//! swapped for extreme ones) and parsed. A parser may refuse a mutant, never panic, and
//! never allocate beyond the memory budget (a counting allocator measures the peak of
//! each parse).
//!
//! `NERFPRIOR_FUZZ_SECONDS` sets the run's length (default 20 s, for CI); the long runs
//! recorded in BENCHMARKS.md set it to an hour. `NERFPRIOR_FUZZ_SEED` picks the stream.
//! A finding prints the parser, the seed and the iteration, and keeps the input in
//! `target/fuzz-findings/`.

use geom::rng::Rng;
use std::alloc::{GlobalAlloc, Layout, System};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// The memory budget the parsers are run under, and what a parse may allocate beyond it
/// (the parser's own bookkeeping around what it checks against the budget).
const BUDGET: usize = 256 << 20;
const SLACK: usize = 64 << 20;

struct Counting;

static CURRENT: AtomicUsize = AtomicUsize::new(0);
static PEAK: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc(layout);
        if !p.is_null() {
            let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = System.alloc_zeroed(layout);
        if !p.is_null() {
            let now = CURRENT.fetch_add(layout.size(), Ordering::Relaxed) + layout.size();
            PEAK.fetch_max(now, Ordering::Relaxed);
        }
        p
    }

    unsafe fn dealloc(&self, p: *mut u8, layout: Layout) {
        System.dealloc(p, layout);
        CURRENT.fetch_sub(layout.size(), Ordering::Relaxed);
    }

    unsafe fn realloc(&self, p: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let q = System.realloc(p, layout, new_size);
        if !q.is_null() {
            if new_size >= layout.size() {
                let now = CURRENT.fetch_add(new_size - layout.size(), Ordering::Relaxed) + new_size - layout.size();
                PEAK.fetch_max(now, Ordering::Relaxed);
            } else {
                CURRENT.fetch_sub(layout.size() - new_size, Ordering::Relaxed);
            }
        }
        q
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Numbers no valid file holds in that place, swapped in for a number of a text file.
const EXTREMES: [&str; 14] = [
    "0",
    "-1",
    "-0",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "4294967296",
    "18446744073709551616",
    "99999999999999",
    "0.5",
    "1e30",
];

/// One to four random changes of `bytes`; `text` also swaps numbers for extreme ones.
fn mutate(bytes: &[u8], text: bool, rng: &mut Rng) -> Vec<u8> {
    let mut b = bytes.to_vec();
    let pos = |b: &Vec<u8>, rng: &mut Rng| (rng.next_u64() % (b.len() as u64 + 1)) as usize;
    for _ in 0..1 + rng.next_u64() % 4 {
        match rng.next_u64() % if text { 8 } else { 7 } {
            0 if !b.is_empty() => {
                let i = pos(&b, rng).min(b.len() - 1);
                b[i] ^= 1 << (rng.next_u64() % 8);
            }
            1 if !b.is_empty() => {
                let i = pos(&b, rng).min(b.len() - 1);
                b[i] = rng.next_u64() as u8;
            }
            2 => {
                let i = pos(&b, rng);
                let n = (1 + rng.next_u64() % 16) as usize;
                b.drain(i..(i + n).min(b.len()));
            }
            3 => {
                let i = pos(&b, rng);
                let n = 1 + rng.next_u64() % 8;
                let junk: Vec<u8> = (0..n).map(|_| rng.next_u64() as u8).collect();
                b.splice(i..i, junk);
            }
            4 => {
                let (i, j) = (pos(&b, rng), pos(&b, rng));
                let (i, j) = (i.min(j), i.max(j).min(i.min(j) + 256));
                let piece = b[i..j].to_vec();
                let at = pos(&b, rng);
                b.splice(at..at, piece);
            }
            5 => {
                let i = pos(&b, rng);
                b.truncate(i);
            }
            6 if b.len() >= 8 => {
                // A little-endian count or size of a binary format set to an extreme.
                let i = pos(&b, rng).min(b.len() - 8);
                let v: u64 = [u64::MAX, 1 << 40, 1 << 31, u32::MAX as u64, 0][(rng.next_u64() % 5) as usize];
                b[i..i + 8].copy_from_slice(&v.to_le_bytes());
            }
            7 => swap_number(&mut b, rng),
            _ => {}
        }
    }
    b
}

/// Replaces one number of a text with an extreme one.
fn swap_number(b: &mut Vec<u8>, rng: &mut Rng) {
    let starts: Vec<usize> = (0..b.len())
        .filter(|&i| b[i].is_ascii_digit() && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'.')))
        .collect();
    if starts.is_empty() {
        return;
    }
    let s = starts[(rng.next_u64() % starts.len() as u64) as usize];
    let mut e = s;
    while e < b.len() && (b[e].is_ascii_digit() || b".eE-+".contains(&b[e])) {
        e += 1;
    }
    let new = EXTREMES[(rng.next_u64() % EXTREMES.len() as u64) as usize];
    b.splice(s..e, new.bytes());
}

/// A parser under test: the file it mutates (`seed`, with `rel` its place in the dataset
/// or folder `dir`) and how the mutant is parsed (given `dir`, the file and its bytes).
struct Target {
    name: &'static str,
    dir: PathBuf,
    rel: &'static str,
    seed: Vec<u8>,
    text: bool,
    parse: fn(&Path, &Path, &[u8]),
}

fn target(name: &'static str, dir: &Path, rel: &'static str, text: bool, parse: fn(&Path, &Path, &[u8])) -> Target {
    let seed = std::fs::read(dir.join(rel)).unwrap_or_else(|e| panic!("{}: {e}", dir.join(rel).display()));
    Target { name, dir: dir.to_path_buf(), rel, seed, text, parse }
}

/// The mutant written in place, then the dataset loaded as `inspect` loads it.
fn load(dir: &Path, file: &Path, bytes: &[u8]) {
    std::fs::write(file, bytes).unwrap();
    let _ = data::load(dir, &data::LoadOptions { decode: false, ..Default::default() });
}

/// The mutant written in place, then the COLMAP model read.
fn colmap(dir: &Path, file: &Path, bytes: &[u8]) {
    std::fs::write(file, bytes).unwrap();
    let _ = data::formats::colmap::read(dir);
}

/// COLMAP's binary model of `scene` (cameras as PINHOLE), in `dir`.
fn write_colmap_bin(scene: &data::Scene, dir: &Path) {
    std::fs::create_dir_all(dir).unwrap();
    let k = &scene.frames[0].intrinsics;
    let mut cams = 1u64.to_le_bytes().to_vec();
    cams.extend(1u32.to_le_bytes());
    cams.extend(1u32.to_le_bytes()); // PINHOLE
    cams.extend((k.width as u64).to_le_bytes());
    cams.extend((k.height as u64).to_le_bytes());
    [k.fx, k.fy, k.cx, k.cy].iter().for_each(|v| cams.extend(v.to_le_bytes()));
    let mut imgs = (scene.frames.len() as u64).to_le_bytes().to_vec();
    for (i, f) in scene.frames.iter().enumerate() {
        let (r, t) = f.pose.to_w2c();
        let q = glam::DQuat::from_mat3(&r);
        imgs.extend((i as u32 + 1).to_le_bytes());
        [q.w, q.x, q.y, q.z, t.x, t.y, t.z].iter().for_each(|v| imgs.extend(v.to_le_bytes()));
        imgs.extend(1u32.to_le_bytes());
        imgs.extend(f.image_path.file_name().unwrap().to_str().unwrap().as_bytes());
        imgs.push(0);
        imgs.extend(1u64.to_le_bytes());
        imgs.extend(1.5f64.to_le_bytes());
        imgs.extend(2.5f64.to_le_bytes());
        imgs.extend(1i64.to_le_bytes());
    }
    let mut pts = 1u64.to_le_bytes().to_vec();
    pts.extend(1u64.to_le_bytes());
    [0.5f64, 1.0, 1.5].iter().for_each(|v| pts.extend(v.to_le_bytes()));
    pts.extend([10u8, 20, 30]);
    pts.extend(0.5f64.to_le_bytes());
    pts.extend(1u64.to_le_bytes());
    pts.extend(1i32.to_le_bytes());
    pts.extend(0i32.to_le_bytes());
    std::fs::write(dir.join("cameras.bin"), cams).unwrap();
    std::fs::write(dir.join("images.bin"), imgs).unwrap();
    std::fs::write(dir.join("points3D.bin"), pts).unwrap();
}

/// Every parser of user input, each with a valid file to start from, in `root`.
fn targets(root: &Path) -> Vec<Target> {
    let room = root.join("room");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_nerfprior"))
        .args(["synth", "room", "--views", "4", "--width", "24", "--height", "18", "--out"])
        .arg(&room)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let scene = data::load(&room, &data::LoadOptions::default()).unwrap();
    let (colmap_text, colmap_bin, frames, nrgbd) =
        (root.join("colmap"), root.join("colmap-bin"), root.join("frames"), root.join("nrgbd"));
    data::formats::colmap::write(&scene, &colmap_text).unwrap();
    copy_images(&colmap_text.join("images"), &colmap_bin.join("images"));
    write_colmap_bin(&scene, &colmap_bin.join("sparse/0"));
    data::formats::rgbd_frames::write(&scene, &frames).unwrap();
    data::formats::neural_rgbd::write(&scene, &nrgbd).unwrap();
    let mono = room.join("monosdf");
    let prior_toml = root.join("prior.toml");
    std::fs::write(&prior_toml, prior::config::PriorConfig::preset(prior::config::Preset::Indoor).to_toml()).unwrap();
    let surface_toml = root.join("surface.toml");
    std::fs::write(&surface_toml, surface::SurfaceConfig::preset(surface::Preset::Indoor).to_toml()).unwrap();
    let mut tensors = engine::checkpoint::Tensors::default();
    tensors.insert("grid", vec![2, 3], vec![0.5; 6]);
    tensors.insert("mlp.w0", vec![4], vec![1.0, -1.0, 0.25, 8.0]);
    let st = root.join("model.safetensors");
    std::fs::write(&st, tensors.to_bytes().unwrap()).unwrap();
    let ply_ascii = root.join("ascii.ply");
    std::fs::write(
        &ply_ascii,
        "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\nproperty float z\n\
         property uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\n\
         property list uchar int vertex_indices\nproperty uchar label\nend_header\n\
         0 0 0 255 0 0\n1 0 0 0 255 0\n0 1 0 0 0 255\n3 0 1 2 4\n",
    )
    .unwrap();
    let obj = root.join("mesh.obj");
    std::fs::write(&obj, "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nvn 0 0 1\nf 1//1 2//1 3//1\nf 2 4 3\n").unwrap();

    vec![
        target("transforms.json", &room, "transforms.json", true, load),
        target("cameras.npz", &mono, "cameras.npz", false, load),
        target("npy", &mono, "000000_depth.npy", false, |_, p, b| {
            let _ = data::npy::parse_npy(b, p);
        }),
        target("colmap text cameras", &colmap_text, "sparse/0/cameras.txt", true, colmap),
        target("colmap text images", &colmap_text, "sparse/0/images.txt", true, colmap),
        target("colmap text points", &colmap_text, "sparse/0/points3D.txt", true, colmap),
        target("colmap binary cameras", &colmap_bin, "sparse/0/cameras.bin", false, colmap),
        target("colmap binary images", &colmap_bin, "sparse/0/images.bin", false, colmap),
        target("colmap binary points", &colmap_bin, "sparse/0/points3D.bin", false, colmap),
        target("7-Scenes pose", &frames, "rgbd-frames/frame-000000.pose.txt", true, load),
        target("7-Scenes intrinsics", &frames, "camera-intrinsics.txt", true, load),
        target("Neural RGB-D poses", &nrgbd, "poses.txt", true, load),
        target("Neural RGB-D focal", &nrgbd, "focal.txt", true, load),
        target("PLY binary", &room, "mesh_gt.ply", false, |_, p, b| {
            let _ = geom::ply::parse(b, p);
        }),
        target("PLY ascii", root, "ascii.ply", true, |_, p, b| {
            let _ = geom::ply::parse(b, p);
        }),
        target("OBJ", root, "mesh.obj", true, |_, p, b| {
            let _ = geom::obj::parse(&String::from_utf8_lossy(b), p);
        }),
        target("prior TOML", root, "prior.toml", true, |_, _, b| {
            let _ = prior::config::PriorConfig::from_toml(&String::from_utf8_lossy(b), "prior.toml");
        }),
        target("surface TOML", root, "surface.toml", true, |_, _, b| {
            let _ = surface::SurfaceConfig::from_toml(&String::from_utf8_lossy(b), "surface.toml");
        }),
        target("safetensors", root, "model.safetensors", false, |_, p, b| {
            let _ = engine::checkpoint::Tensors::from_bytes(b, p);
        }),
    ]
}

fn copy_images(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
    }
}

#[test]
fn mutated_inputs_never_panic_nor_allocate_beyond_the_budget() {
    // The budget is read once per process: set before any parser runs.
    std::env::set_var("NERFPRIOR_MEMORY_BUDGET", BUDGET.to_string());
    let seconds: f64 = std::env::var("NERFPRIOR_FUZZ_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(20.0);
    let seed: u64 = std::env::var("NERFPRIOR_FUZZ_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(1);
    let tmp = tempfile::tempdir().unwrap();
    let targets = targets(tmp.path());
    // The meter itself: an allocation beyond the limit shows in the peak (reserved only,
    // never touched, so it costs no memory).
    let base = CURRENT.load(Ordering::Relaxed);
    PEAK.store(base, Ordering::Relaxed);
    drop(Vec::<u8>::with_capacity(BUDGET + SLACK + 1));
    assert!(PEAK.load(Ordering::Relaxed) - base > BUDGET + SLACK, "the counting allocator misses allocations");
    let findings = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz-findings");
    let start = std::time::Instant::now();
    let mut rng = Rng::new(seed);
    let (mut runs, mut per_target) = (0u64, vec![0u64; targets.len()]);
    let mut peak_seen = 0usize;
    // Quiet panics: a finding is reported below, with its input.
    std::panic::set_hook(Box::new(|_| {}));
    while start.elapsed().as_secs_f64() < seconds {
        let k = (runs % targets.len() as u64) as usize;
        let t = &targets[k];
        let input = mutate(&t.seed, t.text, &mut rng);
        let path = t.dir.join(t.rel);
        let base = CURRENT.load(Ordering::Relaxed);
        PEAK.store(base, Ordering::Relaxed);
        let result = std::panic::catch_unwind(|| (t.parse)(&t.dir, &path, &input));
        let peak = PEAK.load(Ordering::Relaxed).saturating_sub(base);
        peak_seen = peak_seen.max(peak);
        if result.is_err() || peak > BUDGET + SLACK {
            std::fs::create_dir_all(&findings).unwrap();
            let keep = findings.join(format!("{}-{seed}-{runs}", t.name.replace(' ', "_")));
            std::fs::write(&keep, &input).unwrap();
            let _ = std::panic::take_hook();
            panic!(
                "{}: {} at iteration {runs} of seed {seed} (input kept in {})",
                t.name,
                if result.is_err() { "a panic".to_string() } else { format!("{} MiB allocated", peak >> 20) },
                keep.display()
            );
        }
        // Put the valid file back for the next parse of this target's folder.
        std::fs::write(&path, &t.seed).unwrap();
        per_target[k] += 1;
        runs += 1;
    }
    let _ = std::panic::take_hook();
    eprintln!(
        "{runs} mutants in {:.0} s across {} parsers (at least {} each), no panic, largest allocation peak {} MiB",
        start.elapsed().as_secs_f64(),
        targets.len(),
        per_target.iter().min().unwrap(),
        peak_seen >> 20
    );
    assert!(runs >= targets.len() as u64, "too short a run to reach every parser");
}
