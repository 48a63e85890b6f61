//! A depth camera in the scene, GL-free and deterministic: one ray per pixel, cast through MuJoCo's
//! `mj_multiRay` from the camera's pose over a pinhole grid. A pixel holds the depth along the
//! optical axis (what a depth camera reports, not the range along the ray) and the geom it hit;
//! a pixel that sees nothing within range holds no return.
//!
//! Frames: the camera looks along its +z, +x to the right of the image and +y down it (the
//! computer-vision convention). A pose maps camera coordinates to the world's.

use mujoco_rs::prelude::*;
use serde::{Deserialize, Serialize};

/// The camera's intrinsics and where it is mounted.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Optical centre in the world, m.
    pub position: [f64; 3],
    /// The point the optical axis passes through, m.
    pub look_at: [f64; 3],
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Vertical field of view, degrees.
    pub fov_y_deg: f64,
    /// Returns beyond this range (along the ray) are dropped, m.
    pub max_range: f64,
}

impl Default for CameraConfig {
    /// Mounted beside the table on the robot's right (−y), looking down at the cube's resting place
    /// at about 53° from 0.59 m: the hand, which waits 10 cm above the cube at home, stays clear
    /// of the rays to the cube, and the cube's top face covers about 30 pixels of a 25° field over
    /// 96 × 72 (a pixel is ~3.5 mm on the table). Measured, not argued, by tests/camera.rs.
    fn default() -> Self {
        CameraConfig {
            position: [0.5, -0.35, 0.9],
            look_at: [0.5, 0.0, 0.42],
            width: 96,
            height: 72,
            fov_y_deg: 25.0,
            max_range: 2.0,
        }
    }
}

impl CameraConfig {
    /// A mount a camera can have, or what is wrong with it: every coordinate finite, the point
    /// looked at away from the optical centre, the optical axis not vertical (the image's rows are
    /// kept level with the horizon, which a camera looking straight up or down does not define),
    /// at least one pixel, a field of view in (0°, 180°) and a positive range.
    pub fn check(&self) -> Result<(), String> {
        if let Some(v) = self
            .position
            .iter()
            .chain(&self.look_at)
            .find(|v| !v.is_finite())
        {
            return Err(format!(
                "position {:?} and look_at {:?}: every coordinate must be finite, got {v}",
                self.position, self.look_at
            ));
        }
        let axis = sub(self.look_at, self.position);
        let length = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
        if length < 1e-6 {
            return Err(format!(
                "look_at {:?} is the camera's own position: the optical axis needs a direction",
                self.look_at
            ));
        }
        // Horizontal extent of the axis below 1 µm per metre: no horizon to level the rows with.
        if (axis[0] * axis[0] + axis[1] * axis[1]).sqrt() < 1e-6 * length {
            return Err(format!(
                "from {:?} to {:?} the camera looks straight {}: its image rows are kept level with the horizon, which a vertical axis does not define; move look_at sideways",
                self.position,
                self.look_at,
                if axis[2] < 0.0 { "down" } else { "up" }
            ));
        }
        if self.width == 0 || self.height == 0 || !(self.fov_y_deg > 0.0 && self.fov_y_deg < 180.0)
        {
            return Err(format!(
                "width and height must be ≥ 1 and fov_y_deg in (0, 180), got {} × {} and {}",
                self.width, self.height, self.fov_y_deg
            ));
        }
        if !(self.max_range.is_finite() && self.max_range > 0.0) {
            return Err(format!(
                "max_range = {}: must be finite and > 0",
                self.max_range
            ));
        }
        Ok(())
    }

    /// The same camera with its mount turned by `azimuth_deg` about the vertical through the point
    /// it looks at (counter-clockwise seen from above): the same range and elevation, another side
    /// of the table.
    pub fn turned(self, azimuth_deg: f64) -> CameraConfig {
        let (s, c) = azimuth_deg.to_radians().sin_cos();
        let (dx, dy) = (
            self.position[0] - self.look_at[0],
            self.position[1] - self.look_at[1],
        );
        let position = [
            self.look_at[0] + c * dx - s * dy,
            self.look_at[1] + s * dx + c * dy,
            self.position[2],
        ];
        CameraConfig { position, ..self }
    }
}

/// A rigid transform from camera to world coordinates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Rotation; its columns are the camera's x, y, z axes in the world.
    pub rot: [[f64; 3]; 3],
    /// The optical centre in the world, m.
    pub origin: [f64; 3],
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

fn unit(a: [f64; 3]) -> [f64; 3] {
    let n = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}

impl Pose {
    /// The pose of a camera at `position` looking at `look_at`, the image's rows level with the
    /// world's horizontal plane (image "up" towards the world's +z).
    pub fn looking_at(position: [f64; 3], look_at: [f64; 3]) -> Pose {
        let z = unit(sub(look_at, position));
        let x = unit(cross(z, [0.0, 0.0, 1.0]));
        let y = cross(z, x);
        Pose {
            rot: [[x[0], y[0], z[0]], [x[1], y[1], z[1]], [x[2], y[2], z[2]]],
            origin: position,
        }
    }

    /// A direction in camera coordinates, in the world.
    pub fn rotate(&self, v: [f64; 3]) -> [f64; 3] {
        let r = &self.rot;
        std::array::from_fn(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
    }

    /// A point in camera coordinates, in the world.
    pub fn to_world(&self, p: [f64; 3]) -> [f64; 3] {
        let v = self.rotate(p);
        [
            v[0] + self.origin[0],
            v[1] + self.origin[1],
            v[2] + self.origin[2],
        ]
    }

    /// This pose moved by `delta`, a small rigid error expressed in the camera's own frame
    /// (rotation about the optical centre, then a translation along the camera's axes): what a
    /// miscalibrated extrinsic does to the pose the camera really has.
    pub fn perturbed(&self, delta: &Pose) -> Pose {
        let r = &self.rot;
        let d = &delta.rot;
        let rot = std::array::from_fn(|i| {
            std::array::from_fn(|j| (0..3).map(|k| r[i][k] * d[k][j]).sum())
        });
        let t = self.rotate(delta.origin);
        Pose {
            rot,
            origin: [
                self.origin[0] + t[0],
                self.origin[1] + t[1],
                self.origin[2] + t[2],
            ],
        }
    }
}

/// A depth image: row-major, `width × height`.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Depth along the optical axis, m; `None` where the pixel has no return.
    pub depth: Vec<Option<f64>>,
    /// The geom each pixel's ray hit (the simulator's truth, for the robot's self-filter and for
    /// tests; a real camera has no such channel).
    pub geom: Vec<Option<usize>>,
}

impl DepthImage {
    /// Pixels with a return.
    pub fn returns(&self) -> usize {
        self.depth.iter().filter(|d| d.is_some()).count()
    }
}

/// The camera: its settings with the ray of every pixel precomputed in its own frame.
#[derive(Clone, Debug)]
pub struct Camera {
    /// Settings.
    pub cfg: CameraConfig,
    /// The pose it is mounted at (nominally; a miscalibration moves the real one).
    pub pose: Pose,
    /// Focal length, pixels.
    pub focal: f64,
    rays: Vec<[f64; 3]>,
}

/// MuJoCo geom groups a camera sees: 0 (the program's table, floor and cube) and 2 (the vendor
/// model's visual meshes of the robot); 3 holds the vendor's collision shapes, which a camera must
/// not see.
const VISIBLE_GROUPS: [u8; 6] = [1, 0, 1, 0, 0, 0];
/// The groups without the robot's meshes: a camera that sees through the arm.
const SCENE_GROUPS: [u8; 6] = [1, 0, 0, 0, 0, 0];

impl Camera {
    /// A camera with `cfg`.
    pub fn new(cfg: CameraConfig) -> Camera {
        let focal = cfg.height as f64 / 2.0 / (cfg.fov_y_deg.to_radians() / 2.0).tan();
        let (cx, cy) = (cfg.width as f64 / 2.0, cfg.height as f64 / 2.0);
        let rays = (0..cfg.height)
            .flat_map(|v| {
                (0..cfg.width).map(move |u| {
                    [
                        (u as f64 + 0.5 - cx) / focal,
                        (v as f64 + 0.5 - cy) / focal,
                        1.0,
                    ]
                })
            })
            .collect();
        Camera {
            cfg,
            pose: Pose::looking_at(cfg.position, cfg.look_at),
            focal,
            rays,
        }
    }

    /// The ray through pixel `i` (row-major) in camera coordinates, scaled to unit depth.
    pub fn ray(&self, i: usize) -> [f64; 3] {
        self.rays[i]
    }

    /// The camera-frame point at pixel `i` and depth `z`.
    pub fn back_project(&self, i: usize, z: f64) -> [f64; 3] {
        let r = self.rays[i];
        [r[0] * z, r[1] * z, z]
    }

    /// Take a depth image of the simulation's current state from `pose` (the camera's true pose).
    /// `arm_visible = false` casts through the robot, as if it were not there.
    pub fn capture(
        &self,
        data: &mut MjData<&MjModel>,
        pose: &Pose,
        arm_visible: bool,
    ) -> DepthImage {
        let dirs: Vec<[f64; 3]> = self.rays.iter().map(|r| unit(pose.rotate(*r))).collect();
        let groups = if arm_visible {
            &VISIBLE_GROUPS
        } else {
            &SCENE_GROUPS
        };
        let (geom, dist) = data.multi_ray(
            &pose.origin,
            &dirs,
            Some(groups),
            true,
            None,
            self.cfg.max_range,
            None,
        );
        let mut depth = Vec::with_capacity(dirs.len());
        let mut hit = Vec::with_capacity(dirs.len());
        for (i, (g, d)) in geom.into_iter().zip(dist).enumerate() {
            // The range along a unit ray over the ray's length at unit depth is the depth.
            let r = self.rays[i];
            let norm = (r[0] * r[0] + r[1] * r[1] + 1.0).sqrt();
            match g {
                Some(g) if d >= 0.0 => {
                    depth.push(Some(d / norm));
                    hit.push(Some(g));
                }
                _ => {
                    depth.push(None);
                    hit.push(None);
                }
            }
        }
        DepthImage {
            width: self.cfg.width,
            height: self.cfg.height,
            depth,
            geom: hit,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_turned_mount_keeps_its_range_and_height_and_still_looks_at_the_same_point() {
        let c = CameraConfig::default();
        let t = c.turned(90.0);
        // (0.5, −0.35) about (0.5, 0.0) by +90°: to (0.85, 0.0), counter-clockwise from above.
        assert!(
            (t.position[0] - 0.85).abs() < 1e-12
                && t.position[1].abs() < 1e-12
                && t.position[2] == c.position[2],
            "{t:?}"
        );
        assert_eq!(t.look_at, c.look_at);
        assert_eq!(c.turned(0.0), c);
        // A pose's columns are orthonormal and its optical axis runs through the look-at point.
        let p = Pose::looking_at(t.position, t.look_at);
        let z = p.rotate([0.0, 0.0, 1.0]);
        let to = unit(sub(t.look_at, t.position));
        assert!((0..3).all(|k| (z[k] - to[k]).abs() < 1e-12));
        let x = p.rotate([1.0, 0.0, 0.0]);
        assert!(
            x[2].abs() < 1e-12,
            "image rows level with the horizon: {x:?}"
        );
    }
}
