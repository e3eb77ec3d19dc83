//! Objects must be visible to the default 64 x 64 cameras from 20 to 50 m away.

use nalgebra::Vector3;
use openvln_schemas::{CameraView, Pose};
use openvln_world::camera::{Camera, CameraConfig};
use openvln_world::city::{CityConfig, generate_scene};
use openvln_world::planner::Obstacles;
use openvln_world::world::World;

#[test]
fn objects_show_up_in_the_front_camera_at_20_to_50_m() {
    let world = World::new(generate_scene(0, &CityConfig::default()).unwrap());
    let camera = Camera::new(CameraConfig::default()).unwrap();
    let obstacles = Obstacles {
        world: &world,
        uav: None,
        pad: None,
        radius: 0.3,
    };
    let objects: Vec<_> = world.scene().objects().step_by(7).take(60).collect();
    let (mut visible, mut tried) = (0, 0);
    for object in &objects {
        let c = Vector3::new(
            object.position[0] as f64,
            object.position[1] as f64,
            object.position[2] as f64,
        );
        let top = c.z + object.size[2] as f64 / 2.0;
        for distance in [20.0, 35.0, 50.0] {
            // Look for a free vantage point on a circle around the object, with a clear line of sight.
            for k in 0..16 {
                let a = k as f64 * std::f64::consts::TAU / 16.0;
                let eye = Vector3::new(
                    c.x + distance * a.cos(),
                    c.y + distance * a.sin(),
                    top + 8.0,
                );
                if !obstacles.point_is_free(&eye, 0.5) {
                    continue;
                }
                let to = c - eye;
                let ray = rapier3d::prelude::Ray::new(
                    openvln_world::world::glam_vec(&eye),
                    openvln_world::world::glam_vec(&to.normalize()),
                );
                let first =
                    world
                        .physics
                        .query_pipeline()
                        .cast_ray(&ray, to.norm() as f32 + 5.0, true);
                if first.and_then(|(h, _)| world.instance_of(h)) != Some(object.id) {
                    continue;
                }
                let yaw = to.y.atan2(to.x);
                let pitch_ok = (to.z / to.xy().norm()).atan().abs() < 0.7;
                if !pitch_ok {
                    continue;
                }
                tried += 1;
                let (_, ids) = camera.render_view(
                    &world,
                    &Pose::level(eye.into(), yaw),
                    CameraView::Front,
                    None,
                );
                let pixels = ids.ids.iter().filter(|&&i| i == object.id).count();
                if pixels >= 4 {
                    visible += 1;
                }
                break;
            }
        }
    }
    assert!(
        tried >= 60,
        "found only {tried} unobstructed vantage points"
    );
    assert!(
        visible as f64 >= 0.95 * tried as f64,
        "{visible} of {tried} object views show at least 4 pixels"
    );
}
