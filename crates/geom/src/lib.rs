//! Geometry core of nerfprior: cameras with OpenCV distortion or OpenCV's fisheye model,
//! camera-to-world poses and their conventions, rays through pixel centres, axis-aligned
//! boxes, the scene normalisation (world ↔ normalised frame), triangle meshes with PLY/OBJ
//! I/O and a BVH ray caster.
//!
//! Conventions used everywhere in the project:
//! * poses are camera-to-world, OpenCV camera axes (+x right, +y down, +z forward);
//! * pixel (col, row) has its centre at (col + 0.5, row + 0.5);
//! * depth maps hold z-depth (distance along the optical axis), not ray length.
//!
//! ```
//! use geom::{Intrinsics, Pose, pixel_center_ray};
//! use glam::DVec3;
//! let k = Intrinsics::pinhole(300.0, 300.0, 160.0, 120.0, 320, 240);
//! let pose = Pose::look_at(DVec3::ZERO, DVec3::X, DVec3::Z).unwrap();
//! let ray = pixel_center_ray(&k, &pose, 160, 120);
//! assert!((ray.direction - DVec3::X).length() < 1e-2);
//! ```

pub mod aabb;
pub mod align;
pub mod bvh;
pub mod camera;
pub mod glb;
pub mod memory;
pub mod mesh;
pub mod normalize;
pub mod obj;
pub mod ply;
pub mod pose;
pub mod ray;
pub mod rng;

pub use aabb::Aabb;
pub use bvh::{Bvh, Hit};
pub use camera::{Distortion, Fisheye, Intrinsics};
pub use memory::{memory_budget, MemoryBudget};
pub use mesh::{label, TriMesh};
pub use normalize::Normalization;
pub use ply::MeshIoError;
pub use pose::{Convention, Pose, PoseError};
pub use ray::{image_rays, pixel_center_ray, pixel_ray, Ray};

/// Reads a triangle mesh, choosing the format by the file's extension (`.ply` or `.obj`,
/// any case).
pub fn read_mesh(path: &std::path::Path) -> Result<TriMesh, MeshIoError> {
    let ext = path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase());
    match ext.as_deref() {
        Some("ply") => ply::read(path),
        Some("obj") => obj::read(path),
        _ => Err(MeshIoError::UnknownFormat { path: path.to_path_buf() }),
    }
}

/// The mesh file extensions [`write_mesh`] writes.
pub const MESH_EXTENSIONS: &str = ".ply, .obj or .glb";

/// Writes a triangle mesh atomically, choosing the format by the file's extension (any
/// case): `.ply` (binary, with normals, colours and labels), `.obj` (with colours) or
/// `.glb` (binary glTF 2.0, with colours: what web viewers and 3D tools open).
pub fn write_mesh(path: &std::path::Path, mesh: &TriMesh) -> Result<(), MeshIoError> {
    check_mesh_extension(path)?;
    match path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).as_deref() {
        Some("obj") => obj::write(path, mesh),
        Some("glb") => glb::write(path, mesh),
        _ => ply::write(path, mesh),
    }
}

/// Refuses an output path whose extension [`write_mesh`] does not write, before any work.
pub fn check_mesh_extension(path: &std::path::Path) -> Result<(), MeshIoError> {
    match path.extension().map(|e| e.to_string_lossy().to_ascii_lowercase()).as_deref() {
        Some("ply" | "obj" | "glb") => Ok(()),
        _ => {
            Err(MeshIoError::invalid(path, format!("unknown mesh format: the file name must end in {MESH_EXTENSIONS}")))
        }
    }
}

/// Creates the folder `path` and its parents; a path that exists but is not a folder (a
/// file given as an output folder) is an error that says so, not the system's "File
/// exists".
pub fn create_dir_all(path: &std::path::Path) -> std::io::Result<()> {
    if path.exists() && !path.is_dir() {
        return Err(std::io::Error::new(
            std::io::ErrorKind::AlreadyExists,
            "exists and is not a folder (an output folder was expected)",
        ));
    }
    std::fs::create_dir_all(path)
}

/// How long a temporary must have been left unwritten before it counts as stale.
pub const STALE_AFTER: std::time::Duration = std::time::Duration::from_secs(600);

/// Removes the temporary files [`write_atomic`] leaves in `dir` when its process is killed
/// between writing and renaming (`.NAME.XXXXXX.tmp`) once they have not been written for
/// [`STALE_AFTER`] (a live writer writes its temporary in one go and renames it at once).
/// Best effort: errors are ignored, the outputs themselves are never touched.
pub fn remove_stale_temporaries(dir: &std::path::Path) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let Some(stem) = name.strip_prefix('.').and_then(|n| n.strip_suffix(".tmp")) else { continue };
        if !stem.contains('.') {
            continue;
        }
        let old = e.metadata().and_then(|m| m.modified()).ok().and_then(|t| t.elapsed().ok()) >= Some(STALE_AFTER);
        if old && e.file_type().is_ok_and(|t| t.is_file()) {
            let _ = std::fs::remove_file(e.path());
        }
    }
}

/// Writes `bytes` to `path` atomically: to a temporary file `.NAME.XXXXXX.tmp` in the same
/// folder (`tempfile`), synced, then renamed over the target, so a crash never leaves a
/// half-written output under its final name.
pub fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(std::path::Path::new("."));
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let prefix = format!(".{name}.");
    let mut tmp = tempfile::Builder::new().prefix(&prefix).suffix(".tmp").tempfile_in(dir)?;
    tmp.write_all(bytes)?;
    tmp.as_file().sync_all()?;
    tmp.persist(path).map_err(|e| e.error)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn stale_temporaries_go_and_everything_else_stays() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path();
        let stale = p.join(".checkpoint.safetensors.a1B2c3.tmp");
        let output = p.join("metrics.json");
        let other = p.join(".notes.tmp");
        let fresh = p.join(".mesh.ply.x9Y8z7.tmp");
        for f in [&stale, &output, &other, &fresh] {
            std::fs::write(f, b"x").unwrap();
        }
        let long_ago = std::time::SystemTime::now() - 2 * super::STALE_AFTER;
        for f in [&stale, &output, &other] {
            std::fs::File::options().write(true).open(f).unwrap().set_modified(long_ago).unwrap();
        }
        super::remove_stale_temporaries(p);
        assert!(fresh.exists(), "a recent temporary may be a live writer's");
        assert!(!stale.exists(), "an old temporary is removed");
        assert!(output.exists() && other.exists(), "outputs and other dot files stay");
        // An atomic write leaves the output and no temporary.
        super::write_atomic(&output, b"new").unwrap();
        assert_eq!(std::fs::read(&output).unwrap(), b"new");
        let left: Vec<String> = std::fs::read_dir(p)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(".metrics.json."))
            .collect();
        assert!(left.is_empty(), "{left:?}");
        // A file given where a folder is wanted is named as such.
        let e = super::create_dir_all(&output).unwrap_err().to_string();
        assert!(e.contains("not a folder"), "{e}");
    }
}
