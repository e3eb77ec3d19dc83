use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use proptest::prelude::*;

use super::*;
use crate::city::{SCENE_COUNT, map_params};
use crate::env::Env;

fn env_of(pairs: &[(&str, &str)]) -> Vec<(String, String)> {
    pairs
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
}

/// A fresh config file with `text` (tests run in parallel, so every file gets its own name).
fn temp_file(text: &str) -> PathBuf {
    static NEXT: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!("openvln-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("sim-{}.toml", NEXT.fetch_add(1, Ordering::Relaxed)));
    std::fs::write(&path, text).unwrap();
    path
}

/// Every leaf field of the config as (dotted path, default value).
fn leaves() -> Vec<(String, toml::Value)> {
    fn walk(prefix: &str, table: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
        for (k, v) in table {
            let path = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(t) => walk(&path, t, out),
                v => out.push((path, v.clone())),
            }
        }
    }
    let mut out = Vec::new();
    walk(
        "",
        &toml::Table::try_from(SimConfig::default()).unwrap(),
        &mut out,
    );
    out
}

fn env_key(field: &str) -> String {
    format!(
        "{ENV_PREFIX}{}",
        field.replace('.', "__").to_ascii_uppercase()
    )
}

#[test]
fn file_and_env_overrides_combine() {
    let path = temp_file("[camera]\nwidth = 128\n[episode]\nmax_steps = 50\n");
    let env = [
        ("OPENVLN_SIM__CAMERA__HEIGHT".to_string(), "96".to_string()),
        ("OTHER".into(), "x".into()),
    ];
    let c = SimConfig::load_with_env(Some(&path), env).unwrap();
    assert_eq!(
        (c.camera.width, c.camera.height, c.episode.max_steps),
        (128, 96, 50)
    );
    assert_eq!(c.planner, PlannerConfig::default());
}

#[test]
fn given_values_win_and_defaults_only_fill_gaps() {
    // A partial nested table keeps the planner's own default for the field it leaves out.
    let path = temp_file("[planner.limits]\nmax_speed = 5.0\n[camera]\nwidth = 128\nheight = 96\n");
    let env = env_of(&[
        ("OPENVLN_SIM__CAMERA", "{ fog_distance_m = 300.0 }"),
        ("OPENVLN_SIM__EPISODE__MAX_STEPS", "80"),
    ]);
    let c = SimConfig::load_with_env(Some(&path), env).unwrap();
    assert_eq!(c.planner.limits.max_speed, 5.0);
    assert_eq!(
        c.planner.limits.max_accel,
        PlannerConfig::default().limits.max_accel
    );
    // The section override merges: the file's width and height stay.
    assert_eq!(
        (c.camera.width, c.camera.height, c.camera.fog_distance_m),
        (128, 96, 300.0)
    );
    assert_eq!(c.episode.max_steps, 80);
    // The environment beats the file.
    let env = env_of(&[("OPENVLN_SIM__CAMERA__WIDTH", "32")]);
    assert_eq!(
        SimConfig::load_with_env(Some(&path), env)
            .unwrap()
            .camera
            .width,
        32
    );
}

#[test]
fn bad_config_names_the_problem() {
    let env = env_of(&[("OPENVLN_SIM__CAMERA__WIDHT", "96")]);
    let e = SimConfig::load_with_env(None, env).unwrap_err().to_string();
    assert!(
        e.contains("widht") && e.contains("OPENVLN_SIM__CAMERA__WIDHT"),
        "{e}"
    );
    let e = SimConfig::load_with_env(Some(Path::new("/nonexistent/sim.toml")), []).unwrap_err();
    assert!(e.to_string().contains("/nonexistent/sim.toml"));
}

#[test]
fn malformed_overrides_are_named() {
    let cases = [
        // A whole section set to a plain value.
        ("OPENVLN_SIM__CAMERA", "5"),
        ("OPENVLN_SIM__CAMERA__WIDTH", "abc"),
        ("OPENVLN_SIM__CAMERA__WIDTH", "-3"),
        ("OPENVLN_SIM__CAMERA__WIDTH", "64\nheight = 3"),
        ("OPENVLN_SIM__CAMERA__WIDTH__X", "1"),
        ("OPENVLN_SIM__", "1"),
        ("OPENVLN_SIM__EPISODE__MAX_STEPS", "1e3"),
    ];
    for (key, value) in cases {
        // A valid override beside it must not take the blame.
        let env = env_of(&[(key, value), ("OPENVLN_SIM__EPISODE__SETTLE_TIME_S", "2.0")]);
        match SimConfig::load_with_env(None, env) {
            Err(ConfigError::Invalid { origin, message }) => {
                assert!(
                    origin.contains(key) && !origin.contains("SETTLE"),
                    "{key}: {origin}: {message}"
                );
            }
            other => panic!("{key}={value:?}: expected an error, got {other:?}"),
        }
    }
    // A broken file is blamed on the file, not on a valid override.
    let path = temp_file("[camera]\nwidth = \"wide\"\n");
    let env = env_of(&[("OPENVLN_SIM__CAMERA__HEIGHT", "32")]);
    match SimConfig::load_with_env(Some(&path), env) {
        Err(ConfigError::Invalid { origin, .. }) => assert_eq!(origin, path.display().to_string()),
        other => panic!("expected an error, got {other:?}"),
    }
}

/// Out-of-range values for every numeric setting, as environment overrides.
const OUT_OF_RANGE: &[(&str, &[&str])] = &[
    (
        "city.size_m",
        &[
            "[0.0, 1000.0]",
            "[nan, 1000.0]",
            "[1e9, 1000.0]",
            "[50.0, 1000.0]",
        ],
    ),
    ("city.block_size_m", &["5", "1e30", "nan"]),
    ("city.street_width_m", &["-1", "1000", "inf"]),
    ("city.sidewalk_width_m", &["-1", "10", "nan"]),
    (
        "city.building_height_m",
        &["[-5.0, 40.0]", "[80.0, 40.0]", "[10.0, 1e9]", "[10.0, nan]"],
    ),
    ("city.park_fraction", &["-0.1", "1.5", "nan"]),
    ("city.square_fraction", &["-0.1", "0.7", "nan"]),
    ("city.object_count", &["100000000", "4294967295", "20001"]),
    ("city.park_tree_density_per_ha", &["-1", "1e9", "inf"]),
    ("city.ground_margin_m", &["-1", "1e6", "inf"]),
    ("city.max_primitives", &["0", "999", "1000000000"]),
    ("airframe.mass_kg", &["0", "1e9", "nan"]),
    ("airframe.radius_m", &["-1", "0", "100"]),
    ("airframe.gravity", &["0", "1000", "-inf"]),
    ("airframe.drag_coefficient", &["-0.1", "1e6", "nan"]),
    ("airframe.max_thrust_to_weight", &["1", "0.5", "1e3"]),
    ("airframe.max_tilt_deg", &["0", "90", "nan"]),
    (
        "airframe.physics_dt",
        &["1e-7", "0.1", "nan", "inf", "0", "-0.01"],
    ),
    ("controller.position", &["0", "1e6", "nan"]),
    ("controller.velocity", &["-1", "61", "inf"]),
    ("controller.attitude", &["0", "1e6", "nan"]),
    ("controller.rate", &["0", "61", "nan"]),
    ("planner.limits.max_speed", &["0", "0.5", "1e9", "nan"]),
    ("planner.limits.max_accel", &["0", "100", "inf"]),
    ("planner.clearance_m", &["-1", "6", "nan"]),
    (
        "planner.climb_m",
        &[
            "[0.0]",
            "[-3.0]",
            "[1e9]",
            "[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]",
            "[nan]",
        ],
    ),
    (
        "planner.shorten",
        &[
            "[0.0]",
            "[1.0]",
            "[1.5]",
            "[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9]",
        ],
    ),
    (
        "planner.side_step_m",
        &["[0.0]", "[-3.0]", "[1e9]", "[inf]"],
    ),
    ("planner.check_step_m", &["1e-9", "0", "100", "nan"]),
    ("camera.width", &["0", "100000", "4294967295"]),
    ("camera.height", &["0", "2049"]),
    ("camera.hfov_deg", &["0", "170", "nan"]),
    ("camera.max_range_m", &["0", "1e9", "inf"]),
    ("camera.fog_distance_m", &["0", "1e9", "nan"]),
    ("episode.max_steps", &["0", "10001", "4294967295"]),
    ("episode.max_horizontal_m", &["0", "1e9", "nan"]),
    ("episode.max_vertical_m", &["0", "51", "inf"]),
    ("episode.max_yaw_change_deg", &["0", "360", "nan"]),
    ("episode.stuck_window_steps", &["10001", "4294967295"]),
    ("episode.stuck_min_progress_m", &["-1", "1e9", "nan"]),
    ("episode.bounds_margin_m", &["-1", "1e9", "inf"]),
    ("episode.max_altitude_m", &["0", "1e9", "nan"]),
    ("episode.settle_time_s", &["-1", "1e9", "inf"]),
    ("episode.settle_tolerance_m", &["0", "11", "nan"]),
    ("episode.ground_start_m", &["-1", "1e9", "nan"]),
    ("assistance.lookahead_m", &["-1", "1e9", "nan"]),
    ("assistance.turn_deg", &["-1", "181", "nan"]),
    ("assistance.vertical_m", &["-1", "1e9", "inf"]),
    ("assistance.land_radius_m", &["-1", "1e9", "nan"]),
    ("assistance.take_off_altitude_m", &["-1", "1e9", "nan"]),
    ("assistance.front_obstacle_m", &["-1", "1e9", "nan"]),
    ("assistance.side_obstacle_m", &["-1", "1e9", "inf"]),
    ("assistance.down_obstacle_m", &["-1", "1e9", "nan"]),
    ("assistance.drift_m", &["-1", "1e9", "nan"]),
    ("assistance.target_min_pixels", &["0", "100000000"]),
    ("measures.success_radius_m", &["-1", "1e9", "nan"]),
    ("measures.easy_max_length_m", &["-1", "1e9", "inf"]),
];

/// Settings any value of which is valid.
const UNBOUNDED: &[&str] = &["city.seed"];

#[test]
fn out_of_range_settings_are_rejected_naming_the_field_range_and_variable() {
    for &(field, values) in OUT_OF_RANGE {
        let key = env_key(field);
        for value in values {
            match SimConfig::load_with_env(None, env_of(&[(&key, value)])) {
                Err(ConfigError::Invalid { origin, message }) => {
                    assert!(message.contains(field), "{field}={value}: {message}");
                    assert!(origin.contains(&key), "{field}={value}: origin {origin}");
                    assert!(
                        ["range", "at most", "must", "exceed"]
                            .iter()
                            .any(|w| message.contains(w)),
                        "{field}={value}: the message should say what is allowed: {message}"
                    );
                }
                other => panic!("{field}={value}: expected a range error, got {other:?}"),
            }
        }
    }
    // A value from the file is blamed on the file, not on an override of another field.
    let path = temp_file("[airframe]\nphysics_dt = 1e-7\n");
    let env = env_of(&[("OPENVLN_SIM__CAMERA__HEIGHT", "32")]);
    match SimConfig::load_with_env(Some(&path), env) {
        Err(ConfigError::Invalid { origin, message }) => {
            assert_eq!(origin, path.display().to_string());
            assert_eq!(
                message,
                "airframe.physics_dt = 1e-7 is outside its range [1/2000, 1/60] s"
            );
        }
        other => panic!("expected a range error, got {other:?}"),
    }
}

#[test]
fn every_numeric_setting_has_a_range_test() {
    for (field, value) in leaves() {
        let numeric = match &value {
            toml::Value::Integer(_) | toml::Value::Float(_) => true,
            toml::Value::Array(a) => a.iter().all(|v| v.is_integer() || v.is_float()),
            _ => false,
        };
        if numeric && !UNBOUNDED.contains(&field.as_str()) {
            assert!(
                OUT_OF_RANGE.iter().any(|(f, _)| *f == field),
                "{field} has no out-of-range case"
            );
        }
    }
}

#[test]
fn range_ends_are_accepted() {
    let edges = [
        ("airframe.physics_dt", "0.0005"),
        ("airframe.physics_dt", "0.016666666666666666"),
        ("city.object_count", "6000"),
        ("city.object_count", "0"),
        ("episode.max_steps", "10000"),
        ("episode.stuck_window_steps", "0"),
        ("planner.climb_m", "[]"),
        ("planner.limits.max_speed", "1.0"),
        ("camera.width", "2048"),
        ("controller.rate", "60"),
        ("measures.success_radius_m", "0"),
    ];
    for (field, value) in edges {
        let c = SimConfig::load_with_env(None, env_of(&[(&env_key(field), value)]));
        assert!(c.is_ok(), "{field}={value}: {:?}", c.err());
    }
    // The object count may not exceed the primitive budget it is placed under.
    let env = env_of(&[("OPENVLN_SIM__CITY__OBJECT_COUNT", "6001")]);
    let e = SimConfig::load_with_env(None, env).unwrap_err().to_string();
    assert!(
        e.contains("city.object_count") && e.contains("max_primitives"),
        "{e}"
    );
}

/// A value for a random override: numbers of every size and kind, TOML's specials, arrays,
/// inline tables, and arbitrary text.
fn any_value() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<i64>().prop_map(|v| v.to_string()),
        (0u32..3000).prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:e}")),
        (-2.0f64..400.0).prop_map(|v| format!("{v:?}")),
        prop::sample::select(vec![
            "nan",
            "inf",
            "-inf",
            "1e-7",
            "1e300",
            "4294967295",
            "true",
            "\"x\"",
            "[]",
            "{}"
        ])
        .prop_map(str::to_string),
        prop::collection::vec(-10.0f64..100.0, 0..10).prop_map(|v| format!(
            "[{}]",
            v.iter()
                .map(|x| format!("{x:?}"))
                .collect::<Vec<_>>()
                .join(", ")
        )),
        prop::collection::vec(any::<char>(), 0..16).prop_map(|c| c.into_iter().collect()),
    ]
}

/// A random key: a known field, a known section, or a known field with garbage attached.
fn any_key(fields: Vec<String>) -> impl Strategy<Value = String> {
    let sections: Vec<String> = fields
        .iter()
        .map(|f| f.split('.').next().unwrap().to_string())
        .collect();
    prop_oneof![
        4 => prop::sample::select(fields.clone()),
        1 => prop::sample::select(sections),
        1 => (prop::sample::select(fields), "[a-z_]{0,6}").prop_map(|(f, s)| format!("{f}{s}")),
    ]
}

/// A value of the field's own type, near its default or at an extreme, so that many random
/// configs are valid and reach `Env::new`.
fn typed_value(default: toml::Value) -> BoxedStrategy<String> {
    let float = |d: f64| {
        prop_oneof![
            4 => (0.0f64..3.0).prop_map(move |f| format!("{:?}", d * f)),
            1 => prop::sample::select(vec!["nan", "inf", "-inf", "1e-7", "0.0", "-1.0", "1e30"]).prop_map(str::to_string),
        ]
    };
    match default {
        toml::Value::Integer(d) => prop_oneof![
            4 => (0..=2 * d + 2).prop_map(|v| v.to_string()),
            1 => prop::sample::select(vec![0, 1, 4_294_967_295, 100_000_000, -1]).prop_map(|v: i64| v.to_string()),
        ]
        .boxed(),
        toml::Value::Float(d) => float(d).boxed(),
        toml::Value::Array(items) => {
            // Mostly the default's length: `size_m` and `building_height_m` are pairs.
            let (d, n) = (items.first().and_then(toml::Value::as_float).unwrap_or(1.0), items.len());
            prop_oneof![3 => Just(n..n + 1), 1 => Just(0..10)]
                .prop_flat_map(move |len| prop::collection::vec(float(d), len))
                .prop_map(|v| format!("[{}]", v.join(", ")))
                .boxed()
        }
        toml::Value::Boolean(_) => any::<bool>().prop_map(|b| b.to_string()).boxed(),
        _ => any_value().boxed(),
    }
}

/// A (field, value) pair: mostly well-typed, sometimes anything at all.
fn any_setting() -> impl Strategy<Value = (String, String)> {
    let fields: Vec<String> = leaves().into_iter().map(|l| l.0).collect();
    prop_oneof![
        3 => prop::sample::select(leaves()).prop_flat_map(|(k, d)| typed_value(d).prop_map(move |v| (k.clone(), v))),
        1 => (any_key(fields), any_value()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn random_configs_never_panic_and_valid_ones_run(
        env in prop::collection::vec(any_setting(), 0..5),
        file in prop::collection::vec(any_setting(), 0..4),
        garbage in prop::option::weighted(0.15, prop::collection::vec(any::<char>(), 0..40)),
    ) {
        // The file: `a.b.c = value` lines (dotted keys are TOML), or raw garbage.
        let text = match garbage {
            Some(chars) => chars.into_iter().collect(),
            None => file.iter().map(|(k, v)| format!("{k} = {v}\n")).collect::<String>(),
        };
        let path = temp_file(&text);
        let env: Vec<(String, String)> = env.into_iter().map(|(k, v)| (env_key(&k), v)).collect();
        if let Ok(config) = SimConfig::load_with_env(Some(&path), env) {
            prop_assert_eq!(config.validate(), Ok(()));
            for id in 0..SCENE_COUNT {
                prop_assert!(map_params(id, &config.city).is_ok());
            }
            prop_assert!(Env::new(config).is_ok());
        }
        let _ = std::fs::remove_file(&path);
    }
}

#[test]
fn a_config_sent_as_toml_reads_back_equal() {
    let mut c = SimConfig::default();
    c.airframe.physics_dt = 1.0 / 90.0;
    c.camera.width = 96;
    let back = SimConfig::from_toml_str(&c.to_toml()).unwrap();
    assert_eq!(back, c);
    assert_eq!(
        back.airframe.physics_dt.to_bits(),
        c.airframe.physics_dt.to_bits()
    );
    let e = SimConfig::from_toml_str("[camera]\nwidth = 0").unwrap_err();
    assert!(e.to_string().contains("camera.width"), "{e}");
}

#[test]
fn the_camera_backend_is_chosen_by_name_and_a_wrong_name_is_refused() {
    use crate::camera::CameraBackend;
    assert_eq!(SimConfig::default().camera.backend, CameraBackend::Fast);
    let c = SimConfig::load_with_env(None, env_of(&[("OPENVLN_SIM__CAMERA__BACKEND", "rapier")]))
        .unwrap();
    assert_eq!(c.camera.backend, CameraBackend::Rapier);
    let path = temp_file("[camera]\nbackend = \"fast\"\n");
    assert_eq!(
        SimConfig::load_with_env(Some(&path), [])
            .unwrap()
            .camera
            .backend,
        CameraBackend::Fast
    );
    let e = SimConfig::load_with_env(None, env_of(&[("OPENVLN_SIM__CAMERA__BACKEND", "embree")]))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("embree") && e.contains("fast") && e.contains("rapier"),
        "{e}"
    );
    assert!(e.contains("OPENVLN_SIM__CAMERA__BACKEND"), "{e}");
}
