//! Binary glTF 2.0 (`.glb`) meshes, writing only: one mesh of indexed triangles with
//! positions, per-vertex normals when the mesh has them, and vertex colours (`COLOR_0`,
//! normalised bytes) when it has them, in one buffer. Hand-written because the container
//! is two chunks (the JSON description and the binary buffer) and the crates for glTF
//! are readers; the JSON is built with `serde_json`.
//!
//! glTF's axes are +y up; the mesh is written in its own world frame, unchanged, so a
//! viewer may show a z-up room lying on its side (as it would a z-up PLY).

use crate::ply::{check_writable, MeshIoError};
use crate::TriMesh;
use serde_json::json;
use std::path::Path;

const MAGIC: &[u8; 4] = b"glTF";
const CHUNK_JSON: u32 = 0x4E4F_534A;
const CHUNK_BIN: u32 = 0x004E_4942;
const FLOAT: u32 = 5126;
const UNSIGNED_BYTE: u32 = 5121;
const UNSIGNED_INT: u32 = 5125;
const ARRAY_BUFFER: u32 = 34962;
const ELEMENT_ARRAY_BUFFER: u32 = 34963;

/// Encodes a mesh as a `.glb` file's bytes.
pub fn to_bytes(mesh: &TriMesh) -> Vec<u8> {
    let mut bin: Vec<u8> = Vec::new();
    let mut views = Vec::new();
    let mut accessors = Vec::new();
    let mut attributes = serde_json::Map::new();
    // Each block starts on a 4-byte boundary, as glTF requires of every accessor.
    let mut push_view = |bin: &mut Vec<u8>, bytes: &[u8], target: u32| -> usize {
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        views.push(json!({"buffer": 0, "byteOffset": bin.len(), "byteLength": bytes.len(), "target": target}));
        bin.extend_from_slice(bytes);
        views.len() - 1
    };

    let positions: Vec<u8> = mesh.vertices.iter().flatten().flat_map(|c| c.to_le_bytes()).collect();
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for v in &mesh.vertices {
        for a in 0..3 {
            lo[a] = lo[a].min(v[a]);
            hi[a] = hi[a].max(v[a]);
        }
    }
    let view = push_view(&mut bin, &positions, ARRAY_BUFFER);
    accessors.push(json!({"bufferView": view, "componentType": FLOAT, "count": mesh.vertices.len(), "type": "VEC3", "min": lo, "max": hi}));
    attributes.insert("POSITION".into(), json!(accessors.len() - 1));
    if let Some(normals) = &mesh.normals {
        let bytes: Vec<u8> = normals.iter().flatten().flat_map(|c| c.to_le_bytes()).collect();
        let view = push_view(&mut bin, &bytes, ARRAY_BUFFER);
        accessors.push(json!({"bufferView": view, "componentType": FLOAT, "count": normals.len(), "type": "VEC3"}));
        attributes.insert("NORMAL".into(), json!(accessors.len() - 1));
    }
    if let Some(colors) = &mesh.colors {
        // VEC4 of bytes: glTF requires each vertex's colour to be 4-byte aligned.
        let bytes: Vec<u8> = colors.iter().flat_map(|c| [c[0], c[1], c[2], 255]).collect();
        let view = push_view(&mut bin, &bytes, ARRAY_BUFFER);
        accessors.push(json!({"bufferView": view, "componentType": UNSIGNED_BYTE, "normalized": true, "count": colors.len(), "type": "VEC4"}));
        attributes.insert("COLOR_0".into(), json!(accessors.len() - 1));
    }
    let indices: Vec<u8> = mesh.faces.iter().flatten().flat_map(|i| i.to_le_bytes()).collect();
    let view = push_view(&mut bin, &indices, ELEMENT_ARRAY_BUFFER);
    accessors.push(
        json!({"bufferView": view, "componentType": UNSIGNED_INT, "count": mesh.faces.len() * 3, "type": "SCALAR"}),
    );
    let index_accessor = accessors.len() - 1;
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }

    let doc = json!({
        "asset": {"version": "2.0", "generator": "nerfprior"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        // Without a material, viewers shade the vertex colours as a plain diffuse surface.
        "materials": [{"pbrMetallicRoughness": {"baseColorFactor": [1.0, 1.0, 1.0, 1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0}, "doubleSided": true}],
        "meshes": [{"primitives": [{"attributes": attributes, "indices": index_accessor, "material": 0, "mode": 4}]}],
        "buffers": [{"byteLength": bin.len()}],
        "bufferViews": views,
        "accessors": accessors,
    });
    let mut text = serde_json::to_vec(&doc).unwrap_or_default();
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let total = 12 + 8 + text.len() + 8 + bin.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON.to_le_bytes());
    out.extend_from_slice(&text);
    out.extend_from_slice(&(bin.len() as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_BIN.to_le_bytes());
    out.extend_from_slice(&bin);
    out
}

/// Writes a `.glb` atomically (temporary file, then rename). glTF sizes are 32-bit: a mesh
/// whose file would pass 4 GiB is refused.
pub fn write(path: &Path, mesh: &TriMesh) -> Result<(), MeshIoError> {
    check_writable(path, mesh)?;
    let bytes_per_vertex = 12 + 12 * mesh.normals.is_some() as u64 + 4 * mesh.colors.is_some() as u64;
    let size = mesh.vertices.len() as u64 * bytes_per_vertex + mesh.faces.len() as u64 * 12 + 4096;
    if size > u32::MAX as u64 {
        return Err(MeshIoError::invalid(path, "the mesh is too large for a .glb file (4 GiB at most): write .ply"));
    }
    crate::write_atomic(path, &to_bytes(mesh)).map_err(|e| MeshIoError::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> TriMesh {
        TriMesh {
            vertices: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 2.0]],
            faces: vec![[0, 1, 2], [0, 2, 3]],
            normals: None,
            colors: Some(vec![[255, 0, 0], [0, 255, 0], [0, 0, 255], [9, 9, 9]]),
            face_labels: None,
        }
    }

    fn u32_at(b: &[u8], at: usize) -> u32 {
        u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
    }

    /// The container's header and chunks are as the glTF 2.0 specification lays them out,
    /// and the accessors read back the mesh's positions, colours and indices.
    #[test]
    fn glb_layout_reads_back() {
        let m = square();
        let b = to_bytes(&m);
        assert_eq!(&b[..4], MAGIC);
        assert_eq!(u32_at(&b, 4), 2);
        assert_eq!(u32_at(&b, 8) as usize, b.len());
        let json_len = u32_at(&b, 12) as usize;
        assert_eq!(u32_at(&b, 16), CHUNK_JSON);
        assert!(json_len.is_multiple_of(4));
        let doc: serde_json::Value = serde_json::from_slice(&b[20..20 + json_len]).unwrap();
        let bin_at = 20 + json_len;
        assert_eq!(u32_at(&b, bin_at + 4), CHUNK_BIN);
        let bin = &b[bin_at + 8..bin_at + 8 + u32_at(&b, bin_at) as usize];
        assert_eq!(doc["buffers"][0]["byteLength"].as_u64().unwrap() as usize, bin.len());

        let prim = &doc["meshes"][0]["primitives"][0];
        let read = |accessor: u64| -> &[u8] {
            let a = &doc["accessors"][accessor as usize];
            let v = &doc["bufferViews"][a["bufferView"].as_u64().unwrap() as usize];
            let off = v["byteOffset"].as_u64().unwrap() as usize;
            assert!(off.is_multiple_of(4));
            &bin[off..off + v["byteLength"].as_u64().unwrap() as usize]
        };
        let pos = read(prim["attributes"]["POSITION"].as_u64().unwrap());
        let floats: Vec<f32> = pos.chunks(4).map(|c| f32::from_le_bytes(c.try_into().unwrap())).collect();
        assert_eq!(floats, m.vertices.iter().flatten().copied().collect::<Vec<_>>());
        let pos_acc = &doc["accessors"][prim["attributes"]["POSITION"].as_u64().unwrap() as usize];
        assert_eq!(pos_acc["max"], json!([1.0, 1.0, 2.0]));
        let colours = read(prim["attributes"]["COLOR_0"].as_u64().unwrap());
        assert_eq!(&colours[..8], &[255, 0, 0, 255, 0, 255, 0, 255]);
        let idx = read(prim["indices"].as_u64().unwrap());
        let idx: Vec<u32> = idx.chunks(4).map(|c| u32::from_le_bytes(c.try_into().unwrap())).collect();
        assert_eq!(idx, vec![0, 1, 2, 0, 2, 3]);
        assert!(prim["attributes"].get("NORMAL").is_none());
    }

    #[test]
    fn every_format_writes_by_extension_and_ply_obj_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let m = square();
        for name in ["m.ply", "m.OBJ", "m.glb"] {
            let path = dir.path().join(name);
            crate::write_mesh(&path, &m).unwrap();
            assert!(path.is_file(), "{name}");
            if !name.ends_with("glb") {
                let back = crate::read_mesh(&path).unwrap();
                assert_eq!(back.faces, m.faces, "{name}");
                assert_eq!(back.colors, m.colors, "{name}");
            }
        }
        let err = crate::write_mesh(&dir.path().join("m.stl"), &m).unwrap_err().to_string();
        assert!(err.contains("m.stl") && err.contains(".ply, .obj or .glb"), "{err}");
    }
}
