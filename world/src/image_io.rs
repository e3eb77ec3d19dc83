//! Writing camera frames as PNG for people to look at.

use std::path::Path;

use openvln_schemas::CameraFrame;

#[derive(Debug, thiserror::Error)]
pub enum ImageError {
    #[error("cannot write {path}: {message}")]
    Write { path: String, message: String },
}

pub fn write_rgb_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), ImageError> {
    let err = |message: String| ImageError::Write { path: path.display().to_string(), message };
    let file = std::fs::File::create(path).map_err(|e| err(e.to_string()))?;
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().map_err(|e| err(e.to_string()))?;
    writer.write_image_data(rgb).map_err(|e| err(e.to_string()))
}

/// Depth as colour: near is bright yellow, far is dark blue (a perceptual "inferno"-like ramp).
pub fn colourise_depth(depth: &[f32], max_range: f32) -> Vec<u8> {
    const STOPS: [[f32; 3]; 5] = [[252.0, 255.0, 164.0], [249.0, 142.0, 9.0], [188.0, 55.0, 84.0], [87.0, 16.0, 110.0], [0.0, 0.0, 4.0]];
    depth
        .iter()
        .flat_map(|&d| {
            let s = (d / max_range).clamp(0.0, 1.0).sqrt() * (STOPS.len() - 1) as f32;
            let i = (s.floor() as usize).min(STOPS.len() - 2);
            let f = s - i as f32;
            let c: [u8; 3] = std::array::from_fn(|k| (STOPS[i][k] + (STOPS[i + 1][k] - STOPS[i][k]) * f) as u8);
            c
        })
        .collect()
}

/// All views side by side: RGB on the top row, colour-mapped depth below (equal-sized frames).
pub fn contact_sheet(frames: &[CameraFrame], max_range: f32) -> (u32, u32, Vec<u8>) {
    let (w, h) = frames.first().map_or((0, 0), |f| (f.width as usize, f.height as usize));
    let cols = frames.len();
    let mut out = vec![0u8; cols * w * 2 * h * 3];
    for (c, f) in frames.iter().enumerate() {
        let depth = colourise_depth(&f.depth, max_range);
        for (row, src) in [(0, &f.rgb), (1, &depth)] {
            for y in 0..h {
                let dst = ((row * h + y) * cols * w + c * w) * 3;
                out[dst..dst + w * 3].copy_from_slice(&src[y * w * 3..(y + 1) * w * 3]);
            }
        }
    }
    ((cols * w) as u32, (2 * h) as u32, out)
}

/// Writes `<prefix><view>_rgb.png` and `<prefix><view>_depth.png` for every frame, and
/// `<prefix>sheet.png` with all of them.
pub fn write_frames(dir: &Path, prefix: &str, frames: &[CameraFrame], max_range: f32) -> Result<(), ImageError> {
    std::fs::create_dir_all(dir)
        .map_err(|e| ImageError::Write { path: dir.display().to_string(), message: e.to_string() })?;
    for f in frames {
        let name = f.view.name();
        write_rgb_png(&dir.join(format!("{prefix}{name}_rgb.png")), f.width, f.height, &f.rgb)?;
        let depth = colourise_depth(&f.depth, max_range);
        write_rgb_png(&dir.join(format!("{prefix}{name}_depth.png")), f.width, f.height, &depth)?;
    }
    let (w, h, sheet) = contact_sheet(frames, max_range);
    write_rgb_png(&dir.join(format!("{prefix}sheet.png")), w, h, &sheet)
}
