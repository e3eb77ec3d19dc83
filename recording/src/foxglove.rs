//! Foxglove's JSON message types that a recording uses (`json` messages with `jsonschema`
//! schemas, the encoding Foxglove reads natively), written from their documented fields: time
//! is `{sec, nsec}`, vectors `{x, y, z}`, quaternions `{x, y, z, w}`, colours `{r, g, b, a}` in
//! 0..1, and every array and field the types require is present.

use openvln_schemas::{Pose, PrimitiveShape, SceneGeometry};
use serde_json::{Value, json};

/// Every pose and scene is in this frame (the world frame, ENU).
pub const WORLD_FRAME: &str = "world";

fn object(properties: Value) -> Value {
    let required: Vec<&String> = properties.as_object().expect("an object").keys().collect();
    json!({"type": "object", "properties": properties, "required": required})
}

fn number() -> Value {
    json!({"type": "number"})
}

fn time() -> Value {
    json!({
        "type": "object",
        "properties": {
            "sec": {"type": "integer", "minimum": 0},
            "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}
        },
        "required": ["sec", "nsec"]
    })
}

fn vector3() -> Value {
    object(json!({"x": number(), "y": number(), "z": number()}))
}

fn quaternion() -> Value {
    object(json!({"x": number(), "y": number(), "z": number(), "w": number()}))
}

fn color() -> Value {
    object(json!({"r": number(), "g": number(), "b": number(), "a": number()}))
}

fn pose() -> Value {
    object(json!({"position": vector3(), "orientation": quaternion()}))
}

fn array(items: Value) -> Value {
    json!({"type": "array", "items": items})
}

fn titled(title: &str, mut schema: Value) -> Value {
    schema["title"] = json!(title);
    schema
}

pub const POSE_IN_FRAME: &str = "foxglove.PoseInFrame";
pub const POSES_IN_FRAME: &str = "foxglove.PosesInFrame";
pub const FRAME_TRANSFORM: &str = "foxglove.FrameTransform";
pub const SCENE_UPDATE: &str = "foxglove.SceneUpdate";
pub const RAW_IMAGE: &str = "foxglove.RawImage";

/// The JSON Schema of Foxglove type `name` (one of the constants above).
pub fn schema(name: &str) -> Option<Value> {
    let s = match name {
        POSE_IN_FRAME => {
            object(json!({"timestamp": time(), "frame_id": {"type": "string"}, "pose": pose()}))
        }
        POSES_IN_FRAME => object(json!({
            "timestamp": time(), "frame_id": {"type": "string"}, "poses": array(pose())
        })),
        FRAME_TRANSFORM => object(json!({
            "timestamp": time(),
            "parent_frame_id": {"type": "string"},
            "child_frame_id": {"type": "string"},
            "translation": vector3(),
            "rotation": quaternion()
        })),
        RAW_IMAGE => object(json!({
            "timestamp": time(),
            "frame_id": {"type": "string"},
            "width": {"type": "integer", "minimum": 0},
            "height": {"type": "integer", "minimum": 0},
            "encoding": {"type": "string"},
            "step": {"type": "integer", "minimum": 0},
            "data": {"type": "string", "contentEncoding": "base64"}
        })),
        SCENE_UPDATE => {
            let sized = |extra: Value| {
                let mut p = json!({"pose": pose(), "size": vector3(), "color": color()});
                for (k, v) in extra.as_object().expect("an object") {
                    p[k] = v.clone();
                }
                object(p)
            };
            let entity = object(json!({
                "timestamp": time(),
                "frame_id": {"type": "string"},
                "id": {"type": "string"},
                "lifetime": time(),
                "frame_locked": {"type": "boolean"},
                "metadata": array(object(json!({"key": {"type": "string"}, "value": {"type": "string"}}))),
                "arrows": array(json!({"type": "object"})),
                "cubes": array(sized(json!({}))),
                "spheres": array(sized(json!({}))),
                "cylinders": array(sized(json!({"bottom_scale": number(), "top_scale": number()}))),
                "lines": array(json!({"type": "object"})),
                "triangles": array(json!({"type": "object"})),
                "texts": array(json!({"type": "object"})),
                "models": array(json!({"type": "object"}))
            }));
            let deletion = object(json!({
                "timestamp": time(),
                "type": {"type": "integer", "enum": [0, 1]},
                "id": {"type": "string"}
            }));
            object(json!({"deletions": array(deletion), "entities": array(entity)}))
        }
        _ => return None,
    };
    Some(titled(name, s))
}

/// `{sec, nsec}` of a time in nanoseconds.
pub fn time_of(ns: u64) -> Value {
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

/// `(x, y, z, w)` of `Rz(yaw) * Ry(pitch) * Rx(roll)`, the contract's orientation.
pub fn quaternion_of(roll: f64, pitch: f64, yaw: f64) -> [f64; 4] {
    let q = Pose::level([0.0; 3], yaw);
    let q = Pose { roll, pitch, ..q }.quaternion();
    [q.i, q.j, q.k, q.w]
}

fn pose_json(p: &Pose) -> Value {
    let [x, y, z, w] = quaternion_of(p.roll, p.pitch, p.yaw);
    json!({
        "position": {"x": p.position[0], "y": p.position[1], "z": p.position[2]},
        "orientation": {"x": x, "y": y, "z": z, "w": w}
    })
}

pub fn pose_in_frame(ns: u64, pose: &Pose) -> Value {
    json!({"timestamp": time_of(ns), "frame_id": WORLD_FRAME, "pose": pose_json(pose)})
}

pub fn poses_in_frame(ns: u64, poses: &[Pose]) -> Value {
    let poses: Vec<Value> = poses.iter().map(pose_json).collect();
    json!({"timestamp": time_of(ns), "frame_id": WORLD_FRAME, "poses": poses})
}

/// The world-to-`child` transform of a UAV at `pose`.
pub fn frame_transform(ns: u64, child: &str, pose: &Pose) -> Value {
    let p = pose_json(pose);
    json!({
        "timestamp": time_of(ns),
        "parent_frame_id": WORLD_FRAME,
        "child_frame_id": child,
        "translation": p["position"],
        "rotation": p["orientation"]
    })
}

/// A camera frame's colour image (`rgb8`) and depth image (`32FC1`, metres along the ray, as
/// little-endian floats), each framed `frame` (`{worker}/{view}`).
pub fn raw_images(ns: u64, frame: &str, f: &openvln_schemas::CameraFrame) -> [Value; 2] {
    use base64::Engine;
    let b64 = |bytes: &[u8]| base64::engine::general_purpose::STANDARD.encode(bytes);
    let depth: Vec<u8> = f.depth.iter().flat_map(|d| d.to_le_bytes()).collect();
    let image = |encoding: &str, step: u32, data: String| {
        json!({
            "timestamp": time_of(ns), "frame_id": frame, "width": f.width, "height": f.height,
            "encoding": encoding, "step": step, "data": data
        })
    };
    [
        image("rgb8", 3 * f.width, b64(&f.rgb)),
        image("32FC1", 4 * f.width, b64(&depth)),
    ]
}

/// A scene as one entity (`scene-{id}`, forever): cuboids as cubes, cylinders and cones as
/// cylinders (a cone's top scale 0), balls as spheres, each in the colour the cameras see.
pub fn scene_update(ns: u64, g: &SceneGeometry) -> Value {
    let (mut cubes, mut cylinders, mut spheres) = (Vec::new(), Vec::new(), Vec::new());
    for p in &g.primitives {
        let pose = pose_json(&Pose {
            position: p.center.map(f64::from),
            roll: p.roll as f64,
            pitch: p.pitch as f64,
            yaw: p.yaw as f64,
        });
        let h = p.half_extents;
        let size = json!({"x": 2.0 * h[0] as f64, "y": 2.0 * h[1] as f64, "z": 2.0 * h[2] as f64});
        let c = p.color;
        let color = json!({
            "r": c[0] as f64 / 255.0, "g": c[1] as f64 / 255.0, "b": c[2] as f64 / 255.0, "a": 1.0
        });
        let mut prim = json!({"pose": pose, "size": size, "color": color});
        match p.shape {
            PrimitiveShape::Cuboid => cubes.push(prim),
            PrimitiveShape::Ball => spheres.push(prim),
            PrimitiveShape::Cylinder | PrimitiveShape::Cone => {
                prim["bottom_scale"] = json!(1.0);
                prim["top_scale"] = json!(if p.shape == PrimitiveShape::Cone {
                    0.0
                } else {
                    1.0
                });
                cylinders.push(prim);
            }
        }
    }
    let empty: Vec<Value> = Vec::new();
    json!({
        "deletions": empty,
        "entities": [{
            "timestamp": time_of(ns),
            "frame_id": WORLD_FRAME,
            "id": format!("scene-{}", g.scene),
            "lifetime": time_of(0),
            "frame_locked": false,
            "metadata": [{"key": "scene", "value": g.scene.to_string()}],
            "arrows": empty, "cubes": cubes, "spheres": spheres, "cylinders": cylinders,
            "lines": empty, "triangles": empty, "texts": empty, "models": empty
        }]
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        /// The quaternion rotates as the contract's `Rz(yaw) * Ry(pitch) * Rx(roll)` does.
        #[test]
        fn quaternion_is_the_contract_rotation(
            roll in -3.1f64..3.1, pitch in -1.5f64..1.5, yaw in -3.1f64..3.1
        ) {
            let [x, y, z, w] = quaternion_of(roll, pitch, yaw);
            let q = nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
            let r = nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::z_axis(), yaw)
                * nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), pitch)
                * nalgebra::Rotation3::from_axis_angle(&nalgebra::Vector3::x_axis(), roll);
            let v = nalgebra::Vector3::new(1.0, 2.0, 3.0);
            prop_assert!((q * v - r * v).norm() < 1e-9);
        }
    }

    #[test]
    fn every_schema_requires_what_its_messages_hold() {
        let pose = Pose::level([1.0, 2.0, 3.0], 0.5);
        let g = SceneGeometry {
            scene: 4,
            size: [10.0, 10.0],
            primitives: vec![],
        };
        let frame = openvln_schemas::CameraFrame {
            view: openvln_schemas::CameraView::Front,
            width: 2,
            height: 1,
            rgb: vec![1, 2, 3, 4, 5, 6],
            depth: vec![1.5, 100.0],
        };
        use base64::Engine;
        let [rgb, depth] = raw_images(1, "sim-0/front", &frame);
        let bytes = |v: &Value| {
            base64::engine::general_purpose::STANDARD
                .decode(v["data"].as_str().unwrap())
                .unwrap()
        };
        assert_eq!(bytes(&rgb), frame.rgb);
        assert_eq!(
            (rgb["step"].as_u64(), depth["step"].as_u64()),
            (Some(6), Some(8))
        );
        assert_eq!(bytes(&depth)[..4], 1.5f32.to_le_bytes());
        for (name, msg) in [
            (POSE_IN_FRAME, pose_in_frame(5, &pose)),
            (POSES_IN_FRAME, poses_in_frame(5, &[pose])),
            (FRAME_TRANSFORM, frame_transform(5, "sim-0", &pose)),
            (SCENE_UPDATE, scene_update(5, &g)),
            (RAW_IMAGE, raw_images(5, "sim-0/front", &frame)[1].clone()),
        ] {
            let s = schema(name).unwrap();
            assert_eq!(s["title"], name);
            for k in s["required"].as_array().unwrap() {
                assert!(msg.get(k.as_str().unwrap()).is_some(), "{name} lacks {k}");
            }
        }
        assert!(schema("foxglove.Nope").is_none());
    }
}
