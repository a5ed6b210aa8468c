//! TensoRF's schedule as fractions of the run: log-linear resolution growth, and the
//! occupancy mask recomputed at a few steps, the box shrunk to the occupied cells at the
//! first.

use super::{bbox32, Optimizers, TrainError, Trainer};
use crate::config::resolution_for;
use rayon::prelude::*;
use render::{grid_step, OccupancyGrid};

impl Trainer<'_> {
    /// Upsampling and mask updates due at the current step.
    pub(super) fn apply_schedule(&mut self) -> Result<(), TrainError> {
        let cfg = self.config.clone();
        while self.masks_done < cfg.mask_update_at.len()
            && self.step >= cfg.step_at(cfg.mask_update_at[self.masks_done]).max(1)
        {
            self.update_mask(self.masks_done == 0)?;
            self.masks_done += 1;
        }
        while self.upsamples_done < cfg.upsample_at.len()
            && self.step >= cfg.step_at(cfg.upsample_at[self.upsamples_done]).max(1)
        {
            self.upsamples_done += 1;
            let res = resolution_for(cfg.voxels_after(self.upsamples_done), self.field.bbox.extent().to_array());
            self.set_resolution(res, None);
        }
        Ok(())
    }

    /// Resamples both tensors to `res` (over `region` of the current box, in unit
    /// coordinates, when the box shrinks), resets the optimiser state as TensoRF does, and
    /// recomputes the march step.
    fn set_resolution(&mut self, res: [usize; 3], region: Option<([f32; 3], [f32; 3])>) {
        let (lo, hi) = region.unwrap_or(([0.0; 3], [1.0; 3]));
        self.field.density = self.field.density.resample_region(lo, hi, res);
        self.field.appearance = self.field.appearance.resample_region(lo, hi, res);
        self.field.config.resolution = res;
        self.opt = Optimizers::new(&self.field, &self.config, self.step);
        self.march_step = grid_step(&bbox32(&self.field.bbox), res.map(|r| r as u32), self.config.step_ratio);
    }

    /// Recomputes the occupancy mask from the field's alpha at the march step (dilated by
    /// one cell, TensoRF's 3³ max-pool); with `shrink`, first shrinks the box to the
    /// occupied cells.
    fn update_mask(&mut self, shrink: bool) -> Result<(), TrainError> {
        let res = self.field.config.resolution.map(|r| (r as u32).clamp(2, 256));
        let step = self.march_step;
        let field = &self.field;
        let grid = OccupancyGrid::build(bbox32(&field.bbox), res, crate::config::ALPHA_MASK_THRESHOLD, |p| {
            let mut a = vec![0.0; p.len() / 3];
            a.par_chunks_mut(4096).zip(p.par_chunks(4096 * 3)).for_each(|(o, q)| field.alpha_at(q, step, o));
            a
        })?
        .dilated(1);
        // A mask built before the field has any density would be empty and stop training
        // for good (no samples, no gradients): keep marching the whole box until it has.
        if grid.count_occupied() * 10_000 < grid.num_cells() {
            return Ok(());
        }
        if shrink {
            if let Some(ob) = grid.occupied_bounds() {
                let old = self.field.bbox;
                let new_box = ob.to_aabb();
                let ext = old.extent();
                let lo = ((new_box.min - old.min) / ext).as_vec3().to_array();
                let hi = ((new_box.max - old.min) / ext).as_vec3().to_array();
                let shrinks =
                    (new_box.extent().x * new_box.extent().y * new_box.extent().z) < 0.98 * (ext.x * ext.y * ext.z);
                if shrinks {
                    self.field.bbox = new_box;
                    let res =
                        resolution_for(self.config.voxels_after(self.upsamples_done), new_box.extent().to_array());
                    self.set_resolution(res, Some((lo, hi)));
                }
            }
        }
        self.occupancy = Some(grid);
        Ok(())
    }
}
