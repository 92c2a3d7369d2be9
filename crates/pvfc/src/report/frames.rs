//! Camera frames for a pixels-mode run's report: the frame the scenario's camera renders at the
//! true pose, at a few times, as half-size PNGs (base64, for `data:` images in the page). The
//! frames are re-rendered, so their sensor noise is another draw than the run's.

use super::run::RunData;
use crate::camera::Target;
use crate::scenario::Setup;
use crate::sim::VisionMode;
use crate::vision::render_frame;
use rand::SeedableRng;
use serde_json::{json, Value};

/// Frames rendered for a report, at most.
pub const REPORT_FRAMES: usize = 30;

/// `{"scale": 2, "frames": [{"t", "png"}]}` for a pixels-mode run, `None` otherwise (or if no
/// frame can be rendered).
pub fn rendered_frames(run: &RunData, setup: &Setup, count: usize) -> Option<Value> {
    if setup.sim.vision != VisionMode::Pixels || count == 0 {
        return None;
    }
    let t = run.column("t")?;
    let w = &setup.world;
    let settings = setup.sim.pixels.render_settings();
    let mut rng = rand::rngs::StdRng::seed_from_u64(setup.sim.seed);
    let step = t.len().div_ceil(count).max(1);
    let mut frames = Vec::new();
    for &ti in t.iter().step_by(step) {
        let g_co = w.g_wc.inverse() * w.target_pose(ti);
        let visible = Target {
            points: (0..w.target.points.len())
                .filter(|&i| {
                    !setup
                        .sim
                        .occlusions
                        .iter()
                        .any(|o| o.dot == i && o.hides_at(ti))
                })
                .map(|i| w.target.points[i])
                .collect(),
        };
        let Ok(image) = render_frame(&w.camera, &g_co, &visible, &settings, &mut rng) else {
            continue;
        };
        let half = image::imageops::resize(
            &image,
            (image.width() / 2).max(1),
            (image.height() / 2).max(1),
            image::imageops::FilterType::Triangle,
        );
        let mut png = Vec::new();
        if half
            .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
            .is_err()
        {
            continue;
        }
        frames.push(json!({ "t": ti, "png": base64(&png) }));
    }
    (!frames.is_empty()).then(|| json!({ "scale": 2, "frames": frames }))
}

/// Standard base64 (RFC 4648, with padding).
fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(ALPHABET[((n >> (18 - 6 * k)) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::base64;

    #[test]
    fn base64_matches_rfc_4648_examples() {
        for (plain, coded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), coded);
        }
    }
}
