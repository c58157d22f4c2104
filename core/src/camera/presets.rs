//! Camera-rig presets mirroring the paper's rigs (§6.1, Fig. 7).
//!
//! Every preset aims its cameras at the face centre it is given (the rig's sample-region
//! centroid), so the same preset frames any actor. Cameras sit on a circle around the vertical
//! (Y) axis through the face centre, at the azimuths listed (positive toward the subject's left,
//! +X). Camera order, and hence view order in a stacked frame, is from the subject's right to
//! left.

use glam::Vec3;

use super::{Camera, CameraRig, Intrinsics, Pose};
use crate::Result;

/// `(name, description)` of every preset.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "mono-front",
        "one helmet camera straight in front of the face, 200 mm, 1280×720",
    ),
    (
        "helmet-narrow",
        "stereo helmet, cameras at ±5°, 200 mm, 1280×720, wide lenses, mild distortion",
    ),
    (
        "helmet-wide",
        "stereo helmet, cameras at ±50°, 200 mm, 1280×720, wide lenses, mild distortion",
    ),
    (
        "helmet-oblique",
        "stereo helmet, cameras at ±90° (side views), 200 mm, 1280×720, wide lenses, mild distortion",
    ),
    (
        "static-stereo",
        "static stereo rig, cameras at ±15°, 1 m, 1176×864, narrow lenses, almost no distortion",
    ),
];

/// Helmet camera: 1280×720, about 97° × 65° field of view, mild barrel distortion.
fn helmet_intrinsics() -> Intrinsics {
    Intrinsics {
        width: 1280,
        height: 720,
        fx: 560.0,
        fy: 560.0,
        cx: 639.5,
        cy: 359.5,
        distortion: [-0.06, 0.012, 0.0, 0.0, 0.0],
    }
}

/// Static-rig camera: 1176×864, about 22° × 16° field of view, almost no distortion.
fn static_intrinsics() -> Intrinsics {
    Intrinsics {
        width: 1176,
        height: 864,
        fx: 3000.0,
        fy: 3000.0,
        cx: 587.5,
        cy: 431.5,
        distortion: [-0.005, 0.0, 0.0, 0.0, 0.0],
    }
}

fn ring(
    name: &str,
    center: Vec3,
    distance: f32,
    azimuths_deg: &[f32],
    k: Intrinsics,
) -> Result<CameraRig> {
    let mut cameras = Vec::new();
    for (i, &az) in azimuths_deg.iter().enumerate() {
        let a = az.to_radians();
        let eye = center + distance * Vec3::new(a.sin(), 0.0, a.cos());
        let cam_name = match (azimuths_deg.len(), i) {
            (1, _) => "front".to_string(),
            (2, 0) => "right".to_string(),
            (2, 1) => "left".to_string(),
            _ => format!("cam{i}"),
        };
        cameras.push(Camera {
            name: cam_name,
            intrinsics: k,
            pose: Pose::look_at(eye, center, Vec3::NEG_Y)?,
        });
    }
    Ok(CameraRig {
        name: name.to_string(),
        cameras,
    })
}

/// The preset called `name`, aimed at `center`; `None` when no preset has that name.
pub(crate) fn preset(name: &str, center: Vec3) -> Option<Result<CameraRig>> {
    let h = helmet_intrinsics();
    Some(match name {
        "mono-front" => ring(name, center, 200.0, &[0.0], h),
        "helmet-narrow" => ring(name, center, 200.0, &[-5.0, 5.0], h),
        "helmet-wide" => ring(name, center, 200.0, &[-50.0, 50.0], h),
        "helmet-oblique" => ring(name, center, 200.0, &[-90.0, 90.0], h),
        "static-stereo" => ring(name, center, 1000.0, &[-15.0, 15.0], static_intrinsics()),
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_preset_is_valid_and_sees_the_face_centre() {
        let c = Vec3::new(0.0, 5.0, 92.0);
        for (name, _) in PRESETS {
            let rig = CameraRig::load(name, c).unwrap();
            rig.validate().unwrap();
            for cam in &rig.cameras {
                let px = cam.project(c).unwrap();
                let k = &cam.intrinsics;
                assert!(
                    (px.x - k.cx).abs() < 0.5 && (px.y - k.cy).abs() < 0.5,
                    "{name}"
                );
            }
        }
        let wide = CameraRig::load("helmet-wide", c).unwrap();
        assert_eq!(wide.len(), 2);
        assert!(wide.depth_axis().z < -0.6);
        let oblique = CameraRig::load("helmet-oblique", c).unwrap();
        assert_eq!(oblique.depth_axis(), Vec3::NEG_Z);
        let d = (wide.cameras[0].center() - c).length();
        assert!((d - 200.0).abs() < 1e-2);
    }
}
