//! The perception module that sees: from a depth image to the cube's centre.
//!
//! 1. Back-project every pixel with a return through the camera's *nominal* pose (the one
//!    perception believes; a miscalibrated camera really stands elsewhere).
//! 2. Drop the robot's own points. The self-filter is perfect here (it reads which geom a ray hit);
//!    a real stack masks the robot by rendering its model at the measured joints, which this
//!    stands in for.
//! 3. Find the table: the median height of the points near its nominal height; fit its plane by
//!    least squares to the points near that height, twice, the second time only to the points the
//!    first fit explains.
//! 4. Segment the cube: points standing clear of the plane, but not higher than a cube, joined
//!    when they lie within two pixels of each other; the largest such region is the cube.
//! 5. Estimate the centre from the visible faces and the cube's known size: the centroid of the
//!    top face (the region's points at the cube's height above the plane) gives x and y; the
//!    plane at that place plus half the edge gives z (the cube rests on the table).

use serde::{Deserialize, Serialize};
use std::borrow::Cow;

use crate::camera::{Camera, DepthImage, Pose};
use crate::depth_errors::DepthErrors;
pub use crate::error::NotSeen;
use crate::scene::SceneConfig;
use ecnp_core::rng::SeededRng;
use mujoco_rs::prelude::*;

/// Segmentation thresholds.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LocateConfig {
    /// The table is looked for this far above and below its nominal top, m.
    pub table_search: f64,
    /// Points within this height of the table found seed the plane fit, m.
    pub table_band: f64,
    /// A point belongs to the cube only if it stands at least this far above the plane, m (or three
    /// times the plane fit's residual, if larger).
    pub min_height: f64,
    /// The top face: points within this of the cube's height above the plane, m (or twice the
    /// plane fit's residual, if larger).
    pub top_band: f64,
    /// Fewer cube points than this is no cube.
    pub min_points: usize,
    /// Cube points join one region across gaps of up to `reach − 1` pixels.
    pub reach: usize,
}

impl LocateConfig {
    /// Every threshold in its range (the heights and bands > 0, at least one point, a reach of at
    /// least one pixel), or the first that is not.
    pub fn check(&self) -> Result<(), String> {
        let heights = [
            ("table_search", self.table_search),
            ("table_band", self.table_band),
            ("min_height", self.min_height),
            ("top_band", self.top_band),
        ];
        if let Some((name, v)) = heights.iter().find(|(_, v)| !(v.is_finite() && *v > 0.0)) {
            return Err(format!("{name} = {v}: must be finite and > 0, m"));
        }
        if self.min_points == 0 || self.reach == 0 {
            return Err(format!(
                "min_points and reach must be at least 1, got {} and {}",
                self.min_points, self.reach
            ));
        }
        Ok(())
    }
}

impl Default for LocateConfig {
    fn default() -> Self {
        LocateConfig {
            table_search: 0.08,
            table_band: 0.015,
            min_height: 0.004,
            top_band: 0.004,
            min_points: 4,
            reach: 2,
        }
    }
}

/// What the module found.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Located {
    /// The cube's estimated centre in the world, m.
    pub centre: [f64; 3],
    /// Points segmented as the cube.
    pub cube_points: usize,
    /// Of them, on its top face.
    pub top_points: usize,
    /// RMS residual of the table plane fit, m.
    pub plane_rms: f64,
}

/// z = a·x + b·y + c, fitted by least squares; `None` if the points do not span a plane.
fn fit_plane(points: &[[f64; 3]]) -> Option<[f64; 3]> {
    let n = points.len() as f64;
    // Centred sums keep the normal equations well conditioned.
    let m = points.iter().fold([0.0; 3], |s, p| {
        [s[0] + p[0] / n, s[1] + p[1] / n, s[2] + p[2] / n]
    });
    let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for p in points {
        let (x, y, z) = (p[0] - m[0], p[1] - m[1], p[2] - m[2]);
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
        sxz += x * z;
        syz += y * z;
    }
    let det = sxx * syy - sxy * sxy;
    if points.len() < 3 || det.abs() < 1e-12 {
        return None;
    }
    let a = (sxz * syy - syz * sxy) / det;
    let b = (syz * sxx - sxz * sxy) / det;
    Some([a, b, m[2] - a * m[0] - b * m[1]])
}

fn height(plane: &[f64; 3], p: &[f64; 3]) -> f64 {
    p[2] - (plane[0] * p[0] + plane[1] * p[1] + plane[2])
}

fn rms(plane: &[f64; 3], points: &[[f64; 3]]) -> f64 {
    (points.iter().map(|p| height(plane, p).powi(2)).sum::<f64>() / points.len() as f64).sqrt()
}

/// The largest region of `mask` on a `width`-wide grid, as pixel indices: pixels join when they lie
/// within `reach` pixels of each other in both directions, so a region survives pixels lost between
/// its points (Euclidean clustering on the image grid).
fn largest_region(mask: &[bool], width: usize, reach: usize) -> Vec<usize> {
    let height = mask.len() / width;
    let mut seen = vec![false; mask.len()];
    let mut best: Vec<usize> = vec![];
    for start in 0..mask.len() {
        if !mask[start] || seen[start] {
            continue;
        }
        seen[start] = true;
        let (mut region, mut stack) = (vec![], vec![start]);
        while let Some(i) = stack.pop() {
            region.push(i);
            let (u, v) = (i % width, i / width);
            for nv in v.saturating_sub(reach)..(v + reach + 1).min(height) {
                for nu in u.saturating_sub(reach)..(u + reach + 1).min(width) {
                    let j = nv * width + nu;
                    if mask[j] && !seen[j] {
                        seen[j] = true;
                        stack.push(j);
                    }
                }
            }
        }
        // Ties go to the region found first (the scan order), so the answer is deterministic.
        if region.len() > best.len() {
            best = region;
        }
    }
    best.sort_unstable();
    best
}

/// Find the cube in `image`, taken by `camera` (back-projected through its nominal pose), in the
/// scene `scene`; `robot_geom` marks the robot's geoms for the self-filter.
pub fn locate(
    image: &DepthImage,
    camera: &Camera,
    robot_geom: &[bool],
    scene: &SceneConfig,
    cfg: &LocateConfig,
) -> Result<Located, NotSeen> {
    let world: Vec<Option<[f64; 3]>> = (0..image.depth.len())
        .map(|i| match (image.depth[i], image.geom[i]) {
            (Some(z), Some(g)) if !robot_geom[g] => {
                Some(camera.pose.to_world(camera.back_project(i, z)))
            }
            _ => None,
        })
        .collect();
    // The table is most of the view: the median height of the points within reach of its nominal
    // top finds it even where a miscalibrated camera sees it centimetres off.
    let nominal = scene.table_top();
    let mut reach: Vec<f64> = world
        .iter()
        .flatten()
        .map(|p| p[2])
        .filter(|z| (z - nominal).abs() < cfg.table_search)
        .collect();
    reach.sort_by(f64::total_cmp);
    let top = reach.get(reach.len() / 2).copied().unwrap_or(nominal);
    let near: Vec<[f64; 3]> = world
        .iter()
        .flatten()
        .filter(|p| (p[2] - top).abs() < cfg.table_band)
        .copied()
        .collect();
    let no_table = NotSeen::NoTable { points: near.len() };
    let first = fit_plane(&near).ok_or(no_table)?;
    let keep = rms(&first, &near).max(0.002) * 3.0;
    let explained: Vec<[f64; 3]> = near
        .iter()
        .filter(|p| height(&first, p).abs() < keep)
        .copied()
        .collect();
    let plane = fit_plane(&explained).ok_or(no_table)?;
    let plane_rms = rms(&plane, &explained);
    let s = scene.cube_size;
    let floor = cfg.min_height.max(3.0 * plane_rms);
    let mask: Vec<bool> = world
        .iter()
        .map(|p| p.is_some_and(|p| (floor..s + 0.01).contains(&height(&plane, &p))))
        .collect();
    let region = largest_region(&mask, image.width, cfg.reach);
    if region.len() < cfg.min_points {
        return Err(NotSeen::NoCube {
            points: region.len(),
            needed: cfg.min_points,
        });
    }
    let points: Vec<[f64; 3]> = region.iter().filter_map(|&i| world[i]).collect();
    let band = cfg.top_band.max(2.0 * plane_rms);
    let on_top: Vec<&[f64; 3]> = points
        .iter()
        .filter(|p| height(&plane, p) >= s - band)
        .collect();
    // A top face hidden from view (or lost to noise) leaves the whole region's centroid.
    let face: Vec<&[f64; 3]> = if on_top.is_empty() {
        points.iter().collect()
    } else {
        on_top
    };
    let n = face.len() as f64;
    let (x, y) = face
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p[0] / n, y + p[1] / n));
    let z = plane[0] * x + plane[1] * y + plane[2] + s / 2.0;
    Ok(Located {
        centre: [x, y, z],
        cube_points: points.len(),
        top_points: face.len(),
        plane_rms,
    })
}

/// A camera with its trial's errors: the extrinsic error drawn once, the frame errors drawn afresh
/// at every look.
pub struct CameraPerception<'c> {
    /// The camera as mounted this trial (the shared one, or its turned copy).
    camera: Cow<'c, Camera>,
    errors: DepthErrors,
    cfg: LocateConfig,
    /// Where the camera really stands this trial.
    true_pose: Pose,
    rng: SeededRng,
}

impl<'c> CameraPerception<'c> {
    /// The perception of one trial, drawing from `rng`.
    /// A mount turned by `errors.turn_deg` is a camera of its own, calibrated there (perception
    /// back-projects through the turned pose).
    pub fn new(
        camera: &'c Camera,
        errors: DepthErrors,
        cfg: LocateConfig,
        mut rng: SeededRng,
    ) -> CameraPerception<'c> {
        let camera = if errors.turn_deg == 0.0 {
            Cow::Borrowed(camera)
        } else {
            Cow::Owned(Camera::new(camera.cfg.turned(errors.turn_deg)))
        };
        let true_pose = camera.pose.perturbed(&errors.draw_extrinsic(&mut rng));
        CameraPerception {
            camera,
            errors,
            cfg,
            true_pose,
            rng,
        }
    }

    /// Take one frame of the simulation as it is now and find the cube in it.
    pub fn perceive(
        &mut self,
        data: &mut MjData<&MjModel>,
        robot_geom: &[bool],
        scene: &SceneConfig,
    ) -> Result<Located, NotSeen> {
        let mut image = self
            .camera
            .capture(data, &self.true_pose, self.errors.arm_occludes);
        self.errors.apply(&mut image, &mut self.rng);
        locate(&image, &self.camera, robot_geom, scene, &self.cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plane_fit_recovers_a_tilted_plane_exactly() {
        let pts: Vec<[f64; 3]> = (0..25)
            .map(|i| (i % 5, i / 5))
            .map(|(i, j)| (i as f64 * 0.1, j as f64 * 0.07))
            .map(|(x, y)| [x, y, 0.02 * x - 0.01 * y + 0.41])
            .collect();
        let p = fit_plane(&pts).unwrap();
        assert!(
            (p[0] - 0.02).abs() < 1e-12
                && (p[1] + 0.01).abs() < 1e-12
                && (p[2] - 0.41).abs() < 1e-12,
            "{p:?}"
        );
        assert_eq!(fit_plane(&pts[..2]), None);
        // Collinear points span no plane.
        assert_eq!(
            fit_plane(&[[0.0, 0.0, 1.0], [1.0, 1.0, 1.0], [2.0, 2.0, 1.0]]),
            None
        );
    }

    #[test]
    fn regions_join_within_reach_and_ties_go_to_the_first() {
        // 5 × 3 grid: with reach 1 (8-connectivity) the diagonal run 0-6-12 is one region and the
        // pair 4, 9 another; the one-pixel gap between them is bridged only with reach 2.
        #[rustfmt::skip]
        let mask = [
            true,  false, false, false, true,
            false, true,  false, false, true,
            false, false, true,  false, false,
        ];
        assert_eq!(largest_region(&mask, 5, 1), vec![0, 6, 12]);
        assert_eq!(largest_region(&mask, 5, 2), vec![0, 4, 6, 9, 12]);
        // Two regions of two: the first in scan order.
        assert_eq!(
            largest_region(&[true, true, false, false, true, true], 6, 1),
            vec![0, 1]
        );
        assert_eq!(largest_region(&[false; 6], 3, 2), Vec::<usize>::new());
    }
}
