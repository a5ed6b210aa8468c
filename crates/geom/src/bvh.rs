//! (being written)
use crate::{Ray, TriMesh};

/// Closest hit of a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    pub t: f64,
    pub face: u32,
    pub u: f64,
    pub v: f64,
}

pub struct Bvh;

impl Bvh {
    pub fn build(_mesh: &TriMesh) -> Self {
        Bvh
    }

    pub fn intersect(&self, _ray: &Ray, _t_max: f64) -> Option<Hit> {
        None
    }
}
