//! `openvln sim ...`

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use openvln_schemas::{AssistanceLevel, EpisodeSpec, Pose, jsonl};
use openvln_world::camera::Camera;
use openvln_world::city::{SCENE_COUNT, generate_scene};
use openvln_world::config::SimConfig;
use openvln_world::env::Env;
use openvln_world::image_io::write_frames;
use openvln_world::route::scripted_episode;
use openvln_world::scripted::fly_scripted;
use openvln_world::world::World;

#[derive(Subcommand)]
pub enum SimCommand {
    /// Print the full configuration (defaults, or a file with its environment overrides) as TOML.
    Config {
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// List the scene set: style, size, primitive and object counts, content hash.
    Scenes {
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Render the five camera views from one pose as PNG (RGB and colour-mapped depth).
    Render {
        #[arg(long)]
        scene: u32,
        /// x,y,z,yaw in metres and degrees (world frame, ENU).
        #[arg(long, value_parser = parse_pose)]
        pose: Pose,
        #[arg(long)]
        out: PathBuf,
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Fly scripted episodes (the reference-path follower) and write frames and results.
    Fly {
        /// Generate one scripted episode in this scene (ignored with --episodes).
        #[arg(long, default_value_t = 0)]
        scene: u32,
        /// Target object instance id (default: the first object about 150 m from open ground).
        #[arg(long)]
        target: Option<u32>,
        /// Fly the episodes of this JSON Lines file instead.
        #[arg(long)]
        episodes: Option<PathBuf>,
        #[arg(long, default_value = "L1")]
        level: AssistanceLevel,
        #[arg(long)]
        out: PathBuf,
        /// Write camera frames for every decision step (otherwise first and last only).
        #[arg(long)]
        all_frames: bool,
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

fn parse_pose(s: &str) -> Result<Pose, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| {
            p.trim()
                .parse::<f64>()
                .map_err(|e| format!("'{p}' in pose '{s}': {e}"))
        })
        .collect::<Result<_, _>>()?;
    match v.as_slice() {
        [x, y, z, yaw] if v.iter().all(|c| c.is_finite()) => {
            Ok(Pose::level([*x, *y, *z], yaw.to_radians()))
        }
        _ => Err(format!(
            "pose '{s}' must be four finite numbers: x,y,z,yaw (metres, degrees)"
        )),
    }
}

pub fn run(command: SimCommand) -> Result<()> {
    match command {
        SimCommand::Config { config } => {
            print!(
                "{}",
                toml::to_string_pretty(&SimConfig::load(config.as_deref())?)?
            );
            Ok(())
        }
        SimCommand::Scenes { config } => {
            let config = SimConfig::load(config.as_deref())?;
            println!(
                "| scene | style | size (m) | primitives | objects | categories | tallest (m) | hash |"
            );
            println!("|---:|---|---|---:|---:|---:|---:|---|");
            for id in 0..SCENE_COUNT {
                let s = generate_scene(id, &config.city)?;
                let cats: std::collections::BTreeSet<_> =
                    s.objects().map(|o| o.category.as_str()).collect();
                println!(
                    "| {id} | {:?} | {}x{} | {} | {} | {} | {:.0} | {} |",
                    s.style,
                    s.size[0],
                    s.size[1],
                    s.primitives.len(),
                    s.objects().count(),
                    cats.len(),
                    s.max_height(),
                    &s.content_hash()[..16]
                );
            }
            Ok(())
        }
        SimCommand::Render {
            scene,
            pose,
            out,
            config,
        } => {
            let config = SimConfig::load(config.as_deref())?;
            let world = World::new(generate_scene(scene, &config.city)?);
            if !world.in_bounds(&pose.position_vector(), config.episode.bounds_margin_m) {
                bail!("pose {:?} is outside scene {scene}", pose.position);
            }
            let camera = Camera::new(config.camera.clone())?;
            let frames = camera.render(&world, &pose, None).frames;
            write_frames(&out, "", &frames, config.camera.max_range_m as f32)?;
            println!("wrote {} views to {}", frames.len(), out.display());
            Ok(())
        }
        SimCommand::Fly {
            scene,
            target,
            episodes,
            level,
            out,
            all_frames,
            config,
        } => {
            let config = SimConfig::load(config.as_deref())?;
            let specs = match episodes {
                Some(path) => openvln_benchmark::episodes::read_episodes(&path, &config)?,
                None => vec![demo_episode(scene, target, &config)?],
            };
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let mut env = Env::new(config.clone())?;
            let mut results = Vec::new();
            for spec in specs {
                results.push(fly_one(&mut env, spec, level, &out, all_frames)?);
            }
            jsonl::write(&out.join("results.jsonl"), &results)?;
            println!(
                "| episode | end | steps | success | oracle | NE (m) | SPL | path (m) | reference (m) |"
            );
            println!("|---|---|---:|---|---|---:|---:|---:|---:|");
            for r in &results {
                let m = &r.metrics;
                println!(
                    "| {} | {:?} | {} | {} | {} | {:.1} | {:.3} | {:.1} | {:.1} |",
                    r.episode_id,
                    r.end_reason,
                    r.steps,
                    m.success,
                    m.oracle_success,
                    m.navigation_error_m,
                    m.spl,
                    m.path_length_m,
                    m.reference_length_m
                );
            }
            println!("\nresults in {}", out.join("results.jsonl").display());
            Ok(())
        }
    }
}

fn demo_episode(scene: u32, target: Option<u32>, config: &SimConfig) -> Result<EpisodeSpec> {
    let world = World::new(generate_scene(scene, &config.city)?);
    let objects: Vec<_> = match target {
        Some(id) => vec![
            world
                .scene()
                .instance(id)
                .with_context(|| format!("scene {scene} has no instance {id}"))?,
        ],
        None => world.scene().objects().collect(),
    };
    objects
        .iter()
        .find_map(|o| scripted_episode(&world, o, 150.0, 0))
        .with_context(|| {
            format!("no open ground about 150 m from the chosen target in scene {scene}")
        })
}

fn fly_one(
    env: &mut Env,
    spec: EpisodeSpec,
    level: AssistanceLevel,
    out: &Path,
    all_frames: bool,
) -> Result<openvln_schemas::EpisodeResult> {
    let dir = out.join(&spec.id);
    std::fs::create_dir_all(&dir)?;
    std::fs::write(
        dir.join("episode.json"),
        serde_json::to_string_pretty(&spec)?,
    )?;
    let range = env.config().camera.max_range_m as f32;
    let bar = indicatif::ProgressBar::new(u64::from(env.config().episode.max_steps))
        .with_message(spec.id.clone());
    bar.set_style(
        indicatif::ProgressStyle::with_template("{msg} [{bar:30}] step {pos}/{len}")
            .expect("valid template"),
    );
    let result = fly_scripted(env, spec, level, |obs, done| -> Result<()> {
        if obs.step > 0 {
            bar.inc(1);
        }
        if obs.step == 0 || all_frames || done {
            write_frames(
                &dir.join("frames"),
                &format!("step{:03}_", obs.step),
                &obs.frames,
                range,
            )?;
        }
        Ok(())
    })?;
    bar.finish_and_clear();
    std::fs::write(
        dir.join("result.json"),
        serde_json::to_string_pretty(&result)?,
    )?;
    Ok(result)
}
