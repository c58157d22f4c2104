//! The VMC protocol mapping (Virtual Motion Capture, <https://protocol.vmc.info/english>):
//! blendshape names, the Unity coordinate frame and the per-frame messages.
//!
//! # Messages, per frame, in this order
//!
//! | address | arguments | |
//! |---|---|---|
//! | `/VMC/Ext/Blend/Val` | `s name, f value` | one per blendshape not dropped by the mapping, rig order |
//! | `/VMC/Ext/Blend/Apply` | none | after the last `Blend/Val` of the frame |
//! | `/VMC/Ext/Bone/Pos` | `s "Head", f px, f py, f pz, f qx, f qy, f qz, f qw` | head pose, Unity frame, metres (`send-pose`) |
//! | `/VMC/Ext/Bone/Pos` | `s "LeftEye"` / `"RightEye"`, `f 0, 0, 0, f qx, qy, qz, qw` | eyeball rotation relative to the head, Unity frame, from the `eyeLook*` weights (`send-eyes`, rigs with gaze shapes) |
//! | `/VMC/Ext/OK` | `i 1` | "loaded": the model's data is being sent |
//! | `/VMC/Ext/T` | `f seconds` | the frame's time: its SMPTE timecode as seconds since midnight (frames since midnight / rate) when the state has one, else the state's `pts_ns`, else the buffer's PTS; without any, the time since the element started |
//!
//! A 32-bit float holds seconds since midnight to within 4 ms, so `round(T × rate)` gives a
//! receiver the frame count since midnight exactly up to 120 fps.
//!
//! # Names
//!
//! ferncap rigs use ARKit-style names (`eyeBlink_L`, `jawOpen`); VMC receivers expect VRM
//! "PerfectSync" names (`EyeBlinkLeft`, `JawOpen`). [`ferncap_core::mapping::perfect_sync_name`]: uppercase the first
//! letter, and replace a final `_L` by `Left` and a final `_R` by `Right`. A mapping file (see
//! [`ferncap_core::mapping`]) can rename, scale, clamp or drop shapes.
//!
//! # Coordinate conversion
//!
//! ferncap's head/rig frame is right-handed, +Y up, the face looking toward +Z, in mm; with +Y
//! up and +Z forward, +X is the subject's **left**. The rig transform puts a head point `x` at
//! `R x + t`.
//!
//! VMC uses Unity's frame: left-handed, +Y up, +Z forward, +X right, metres. A Unity humanoid
//! (and a VRM avatar once imported) faces +Z, so its own left is **−X**.
//!
//! The conversion is the mirror of the X axis, `M = diag(−1, 1, 1)`, and mm → m:
//!
//! * position: `p_U = M t / 1000 = (−tx, ty, tz) / 1000`;
//! * rotation: `R_U = M R M`, which for the quaternion `(qx, qy, qz, qw)` is
//!   `(qx, −qy, −qz, qw)`.
//!
//! Why X: up (+Y) and forward (+Z) already agree between the two frames, and only the
//! left/right axis differs (ferncap +X is the subject's left, Unity +X is the subject's
//! right), so X is the one axis whose mirror keeps the face looking forward and upright.
//! Mirroring Z instead would also make the frame left-handed, but the face would then look
//! toward Unity's −Z, away from where an avatar faces, and left/right would stay swapped.
//! (UniVRM converts VRM 1.0, whose glTF models face +Z like ferncap, the same way.)
//!
//! Why the quaternion: a mirror conjugates rotations, `M R(a, θ) M = R(M a, −θ)` (the axis is
//! mirrored and, because `det M = −1`, the sense of rotation flips). With `a = (ax, ay, az)`,
//! `q_U = (sin(−θ/2) (−ax, ay, az), cos(θ/2)) = (qx, −qy, −qz, qw)`. Then
//! `R_U (M x) / 1000 + p_U = M (R x + t) / 1000`: the converted pose moves the mirrored point
//! exactly where the mirrored, scaled original lands. Unity's `Quaternion * Vector3` uses the
//! same algebra, so these four numbers are what a Unity receiver applies.
//!
//! The pose is the rig transform: the head relative to its nominal place in the camera rig
//! (identity = at the nominal place). Receivers apply it as the Head bone's local pose, as
//! they do for any `/VMC/Ext/Bone/Pos`; most use only its rotation.

use glam::{Quat, Vec3};
use rosc::{OscMessage, OscType};

pub const ADDR_BLEND_VAL: &str = "/VMC/Ext/Blend/Val";
pub const ADDR_BLEND_APPLY: &str = "/VMC/Ext/Blend/Apply";
pub const ADDR_BONE_POS: &str = "/VMC/Ext/Bone/Pos";
pub const ADDR_OK: &str = "/VMC/Ext/OK";
pub const ADDR_TIME: &str = "/VMC/Ext/T";

/// The bone the head pose is sent as.
pub const HEAD_BONE: &str = "Head";
/// The bones the eyeball rotations are sent as (the avatar's left eye is the subject's left).
pub const LEFT_EYE_BONE: &str = "LeftEye";
pub const RIGHT_EYE_BONE: &str = "RightEye";

/// The gaze shapes of the left and right eye among `names`; `None` when there are none.
pub fn gaze_shapes(names: &[String]) -> Option<[ferncap_core::rig::gaze::GazeShapes; 2]> {
    use ferncap_core::rig::gaze::{Eye, GazeShapes};
    let s = [
        GazeShapes::find(names, Eye::Left),
        GazeShapes::find(names, Eye::Right),
    ];
    (s != [GazeShapes::default(); 2]).then_some(s)
}

/// The eye bones' rotations (Unity frame, x, y, z, w) from blend weights in the order the
/// `shapes` index: the gaze the `eyeLook*` weights mean ([`ferncap_core::rig::gaze`]),
/// mirrored into Unity's frame like the head.
pub fn eye_rotations(
    shapes: &[ferncap_core::rig::gaze::GazeShapes; 2],
    weights: &[f32],
) -> [[f32; 4]; 2] {
    use ferncap_core::rig::gaze::{Eye, eye_angles, rotation};
    let mut out = [[0.0; 4]; 2];
    for (k, eye) in [Eye::Left, Eye::Right].into_iter().enumerate() {
        let q = rotation(eye_angles(&shapes[k], eye, weights));
        out[k] = [q.x, -q.y, -q.z, q.w];
    }
    out
}

/// `/VMC/Ext/Bone/Pos (s "LeftEye"/"RightEye", 0, 0, 0, qx, qy, qz, qw)` for eye rotations.
pub fn eye_messages(eyes: &[[f32; 4]; 2]) -> Vec<OscMessage> {
    [LEFT_EYE_BONE, RIGHT_EYE_BONE]
        .iter()
        .zip(eyes)
        .map(|(bone, q)| {
            let mut args = vec![OscType::String(bone.to_string())];
            args.extend([0.0f32; 3].iter().map(|&v| OscType::Float(v)));
            args.extend(q.iter().map(|&v| OscType::Float(v)));
            OscMessage {
                addr: ADDR_BONE_POS.to_string(),
                args,
            }
        })
        .collect()
}

/// A pose in the VMC (Unity) frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UnityPose {
    /// Metres.
    pub position: [f32; 3],
    /// Unit quaternion (x, y, z, w).
    pub rotation: [f32; 4],
}

/// Converts a ferncap rig transform (rotation quaternion x,y,z,w; translation in mm) to the
/// Unity frame: mirror X, mm → m (see the module documentation). The quaternion is
/// normalised; `None` when it is (nearly) zero and has no rotation to convert.
pub fn to_unity(rotation: [f32; 4], translation_mm: [f32; 3]) -> Option<UnityPose> {
    let q = Quat::from_array(rotation);
    let len = q.length();
    if !len.is_finite() || len < 1e-6 {
        return None;
    }
    let q = q / len;
    let t = Vec3::from_array(translation_mm) * 1e-3;
    Some(UnityPose {
        position: [-t.x, t.y, t.z],
        rotation: [q.x, -q.y, -q.z, q.w],
    })
}

/// The `/VMC/Ext/Blend/Val` messages and the closing `/VMC/Ext/Blend/Apply`.
pub fn blend_messages<'a>(weights: impl IntoIterator<Item = (&'a str, f32)>) -> Vec<OscMessage> {
    let mut out: Vec<OscMessage> = weights
        .into_iter()
        .map(|(name, value)| OscMessage {
            addr: ADDR_BLEND_VAL.to_string(),
            args: vec![OscType::String(name.to_string()), OscType::Float(value)],
        })
        .collect();
    out.push(OscMessage {
        addr: ADDR_BLEND_APPLY.to_string(),
        args: vec![],
    });
    out
}

/// `/VMC/Ext/Bone/Pos (s "Head", f px, py, pz, qx, qy, qz, qw)`.
pub fn head_message(pose: &UnityPose) -> OscMessage {
    let mut args = vec![OscType::String(HEAD_BONE.to_string())];
    args.extend(pose.position.iter().map(|&v| OscType::Float(v)));
    args.extend(pose.rotation.iter().map(|&v| OscType::Float(v)));
    OscMessage {
        addr: ADDR_BONE_POS.to_string(),
        args,
    }
}

/// `/VMC/Ext/OK (i 1)` and `/VMC/Ext/T (f seconds)`.
pub fn status_messages(time_s: f32) -> Vec<OscMessage> {
    vec![
        OscMessage {
            addr: ADDR_OK.to_string(),
            args: vec![OscType::Int(1)],
        },
        OscMessage {
            addr: ADDR_TIME.to_string(),
            args: vec![OscType::Float(time_s)],
        },
    ]
}

/// All of a frame's messages in protocol order: blend values, apply, head pose (when given),
/// eye bones (when given), OK, time.
pub fn frame_messages<'a>(
    weights: impl IntoIterator<Item = (&'a str, f32)>,
    head: Option<&UnityPose>,
    eyes: Option<&[[f32; 4]; 2]>,
    time_s: f32,
) -> Vec<OscMessage> {
    let mut out = blend_messages(weights);
    if let Some(p) = head {
        out.push(head_message(p));
    }
    if let Some(e) = eyes {
        out.extend(eye_messages(e));
    }
    out.extend(status_messages(time_s));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use ferncap_core::mapping::perfect_sync_name;

    /// The 52 ARKit blendshapes in ferncap's (ICT-style) spelling, and their PerfectSync
    /// names (Apple's names with the first letter uppercased).
    const ARKIT_52: [(&str, &str); 52] = [
        ("browDown_L", "BrowDownLeft"),
        ("browDown_R", "BrowDownRight"),
        ("browInnerUp", "BrowInnerUp"),
        ("browOuterUp_L", "BrowOuterUpLeft"),
        ("browOuterUp_R", "BrowOuterUpRight"),
        ("cheekPuff", "CheekPuff"),
        ("cheekSquint_L", "CheekSquintLeft"),
        ("cheekSquint_R", "CheekSquintRight"),
        ("eyeBlink_L", "EyeBlinkLeft"),
        ("eyeBlink_R", "EyeBlinkRight"),
        ("eyeLookDown_L", "EyeLookDownLeft"),
        ("eyeLookDown_R", "EyeLookDownRight"),
        ("eyeLookIn_L", "EyeLookInLeft"),
        ("eyeLookIn_R", "EyeLookInRight"),
        ("eyeLookOut_L", "EyeLookOutLeft"),
        ("eyeLookOut_R", "EyeLookOutRight"),
        ("eyeLookUp_L", "EyeLookUpLeft"),
        ("eyeLookUp_R", "EyeLookUpRight"),
        ("eyeSquint_L", "EyeSquintLeft"),
        ("eyeSquint_R", "EyeSquintRight"),
        ("eyeWide_L", "EyeWideLeft"),
        ("eyeWide_R", "EyeWideRight"),
        ("jawForward", "JawForward"),
        ("jawLeft", "JawLeft"),
        ("jawOpen", "JawOpen"),
        ("jawRight", "JawRight"),
        ("mouthClose", "MouthClose"),
        ("mouthDimple_L", "MouthDimpleLeft"),
        ("mouthDimple_R", "MouthDimpleRight"),
        ("mouthFrown_L", "MouthFrownLeft"),
        ("mouthFrown_R", "MouthFrownRight"),
        ("mouthFunnel", "MouthFunnel"),
        ("mouthLeft", "MouthLeft"),
        ("mouthLowerDown_L", "MouthLowerDownLeft"),
        ("mouthLowerDown_R", "MouthLowerDownRight"),
        ("mouthPress_L", "MouthPressLeft"),
        ("mouthPress_R", "MouthPressRight"),
        ("mouthPucker", "MouthPucker"),
        ("mouthRight", "MouthRight"),
        ("mouthRollLower", "MouthRollLower"),
        ("mouthRollUpper", "MouthRollUpper"),
        ("mouthShrugLower", "MouthShrugLower"),
        ("mouthShrugUpper", "MouthShrugUpper"),
        ("mouthSmile_L", "MouthSmileLeft"),
        ("mouthSmile_R", "MouthSmileRight"),
        ("mouthStretch_L", "MouthStretchLeft"),
        ("mouthStretch_R", "MouthStretchRight"),
        ("mouthUpperUp_L", "MouthUpperUpLeft"),
        ("mouthUpperUp_R", "MouthUpperUpRight"),
        ("noseSneer_L", "NoseSneerLeft"),
        ("noseSneer_R", "NoseSneerRight"),
        ("tongueOut", "TongueOut"),
    ];

    #[test]
    fn arkit_names_map_to_perfect_sync() {
        let mut seen = std::collections::HashSet::new();
        for (ours, vmc) in ARKIT_52 {
            assert_eq!(perfect_sync_name(ours), vmc, "{ours}");
            // Already-PerfectSync names and Apple's own spelling pass through.
            assert_eq!(perfect_sync_name(vmc), vmc);
            let apple = format!("{}{}", vmc[..1].to_lowercase(), &vmc[1..]);
            assert_eq!(perfect_sync_name(&apple), vmc);
            assert!(seen.insert(vmc), "{vmc} twice");
        }
        assert_eq!(seen.len(), 52);
        // ICT splits of ARKit shapes.
        assert_eq!(perfect_sync_name("browInnerUp_L"), "BrowInnerUpLeft");
        assert_eq!(perfect_sync_name("browInnerUp_R"), "BrowInnerUpRight");
        assert_eq!(perfect_sync_name("cheekPuff_L"), "CheekPuffLeft");
        // Only a final suffix counts; other names keep their spelling.
        assert_eq!(perfect_sync_name("a_Lb"), "A_Lb");
        assert_eq!(perfect_sync_name("x_l"), "X_l");
        assert_eq!(perfect_sync_name(""), "");
        assert_eq!(perfect_sync_name("éclat_R"), "ÉclatRight");
    }

    fn mirror(v: Vec3) -> Vec3 {
        Vec3::new(-v.x, v.y, v.z)
    }

    fn check_pose(q: Quat, t_mm: Vec3) {
        let u = to_unity(q.to_array(), t_mm.to_array()).unwrap();
        let qu = Quat::from_array(u.rotation);
        let pu = Vec3::from_array(u.position);
        for x in [
            Vec3::new(30.0, 0.0, 0.0),
            Vec3::new(0.0, 40.0, 0.0),
            Vec3::new(0.0, 0.0, 90.0),
            Vec3::new(12.0, -35.0, 77.0),
        ] {
            // Original: head point x lands at R x + t (mm, ferncap frame); mirrored and in m.
            let expect = mirror(q * x + t_mm) * 1e-3;
            // Converted: rotate the mirrored point (m) in the mirrored frame, then translate.
            let got = qu * (mirror(x) * 1e-3) + pu;
            assert!(
                (got - expect).length() < 1e-6,
                "q={q:?} x={x:?}: {got:?} vs {expect:?}"
            );
        }
        assert!((qu.length() - 1.0).abs() < 1e-5);
    }

    #[test]
    fn unity_conversion_mirrors_x_and_scales_to_metres() {
        for deg in [-170.0f32, -90.0, -30.0, 0.0, 15.0, 30.0, 90.0, 179.0] {
            let th = deg.to_radians();
            check_pose(Quat::from_rotation_y(th), Vec3::new(10.0, -20.0, 30.0));
            check_pose(Quat::from_rotation_x(th), Vec3::ZERO);
            check_pose(Quat::from_rotation_z(th), Vec3::new(-5.0, 0.0, 400.0));
            check_pose(
                Quat::from_axis_angle(Vec3::new(1.0, 2.0, -3.0).normalize(), th),
                Vec3::new(1.0, 2.0, 3.0),
            );
        }
        // Exact values for a yaw of 30° about +Y and t = (10, 20, 30) mm.
        let th = 30f32.to_radians();
        let u = to_unity(Quat::from_rotation_y(th).to_array(), [10.0, 20.0, 30.0]).unwrap();
        assert!((u.position[0] + 0.010).abs() < 1e-7);
        assert!((u.position[1] - 0.020).abs() < 1e-7);
        assert!((u.position[2] - 0.030).abs() < 1e-7);
        let expect = [0.0, -(th / 2.0).sin(), 0.0, (th / 2.0).cos()];
        for (a, b) in u.rotation.iter().zip(expect) {
            assert!((a - b).abs() < 1e-6, "{:?}", u.rotation);
        }
        // Turning about +Y by a positive angle turns the face toward ferncap +X, the
        // subject's left; in Unity the subject's left is −X.
        let fwd = Quat::from_rotation_y(th) * Vec3::Z;
        assert!(fwd.x > 0.4);
        let fwd_u = Quat::from_array(u.rotation) * Vec3::Z;
        assert!(fwd_u.x < -0.4 && fwd_u.z > 0.8, "{fwd_u:?}");
        // Identity stays identity; the face keeps looking down +Z.
        let id = to_unity([0.0, 0.0, 0.0, 1.0], [0.0; 3]).unwrap();
        assert_eq!(id.rotation, [0.0, -0.0, -0.0, 1.0]);
        // A non-normalised quaternion is normalised; a zero one is refused.
        let n = to_unity([0.0, 0.0, 0.0, 2.0], [0.0; 3]).unwrap();
        assert_eq!(n.rotation[3], 1.0);
        assert!(to_unity([0.0; 4], [0.0; 3]).is_none());
    }

    #[test]
    fn frame_messages_in_protocol_order() {
        let pose = UnityPose {
            position: [0.1, 0.2, 0.3],
            rotation: [0.0, 0.0, 0.0, 1.0],
        };
        let msgs = frame_messages(
            [("JawOpen", 0.5), ("EyeBlinkLeft", 0.25)],
            Some(&pose),
            None,
            1.5,
        );
        let addrs: Vec<&str> = msgs.iter().map(|m| m.addr.as_str()).collect();
        assert_eq!(
            addrs,
            [
                ADDR_BLEND_VAL,
                ADDR_BLEND_VAL,
                ADDR_BLEND_APPLY,
                ADDR_BONE_POS,
                ADDR_OK,
                ADDR_TIME
            ]
        );
        assert_eq!(
            msgs[0].args,
            vec![OscType::String("JawOpen".into()), OscType::Float(0.5)]
        );
        assert!(msgs[2].args.is_empty());
        assert_eq!(msgs[3].args.len(), 8);
        assert_eq!(msgs[3].args[0], OscType::String("Head".into()));
        assert_eq!(msgs[3].args[1], OscType::Float(0.1));
        assert_eq!(msgs[3].args[7], OscType::Float(1.0));
        assert_eq!(msgs[4].args, vec![OscType::Int(1)]);
        assert_eq!(msgs[5].args, vec![OscType::Float(1.5)]);
        let no_pose = frame_messages([], None, None, 0.0);
        assert_eq!(no_pose.len(), 3);
        assert_eq!(no_pose[0].addr, ADDR_BLEND_APPLY);
    }

    #[test]
    fn eye_bones_follow_the_gaze_weights_mirrored_into_unity() {
        let names: Vec<String> = ["jawOpen", "eyeLookOut_L", "eyeLookIn_L", "eyeLookOut_R"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        // the left eye looks out (toward the subject's left, ferncap +X)
        let shapes = gaze_shapes(&names).unwrap();
        let e = eye_rotations(&shapes, &[0.0, 1.0, 0.0, 0.0]);
        let q = Quat::from_array(e[0]);
        // Unity's +Z forward turns toward the avatar's left, Unity −X
        let d = q * Vec3::Z;
        assert!(d.x < -0.4 && d.z > 0.8, "{d:?}");
        assert!((Quat::from_array(e[1]).angle_between(Quat::IDENTITY)) < 1e-6);
        let msgs = eye_messages(&e);
        assert_eq!(msgs.len(), 2);
        assert_eq!(msgs[0].args[0], OscType::String("LeftEye".into()));
        assert_eq!(msgs[1].args[0], OscType::String("RightEye".into()));
        assert_eq!(msgs[0].args.len(), 8);
        // no gaze shapes, no eye bones
        assert!(gaze_shapes(&names[..1]).is_none());
    }
}
