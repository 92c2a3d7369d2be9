//! An animated GIF of a run: the scene (the arm, hand and object frames, the desired pose, the
//! camera and its frustum, orthographic) beside the camera's image (the features f and the
//! observer's f̄ with their paths so far), stamped with the time.

use super::run::RunData;
use super::scene::{Frame3, Scene};
use crate::error::Error;
use crate::output::AtomicFile;
use image::codecs::gif::{GifEncoder, Repeat};
use image::{Delay, Frame, RgbaImage};
use plotters::element::DashedPathElement;
use plotters::prelude::*;
use std::path::Path;

/// Size and length of the GIF.
#[derive(Clone, Debug)]
pub struct AnimateOptions {
    /// Width of each of the two panels (px); the GIF is twice as wide.
    pub panel: u32,
    /// Frames, at most.
    pub frames: usize,
    /// Playback speed relative to simulated time (0.5: half speed).
    pub speed: f64,
}

impl Default for AnimateOptions {
    fn default() -> Self {
        Self {
            panel: 280,
            frames: 90,
            speed: 1.0,
        }
    }
}

const INK: RGBColor = RGBColor(40, 40, 40);
const ARM: RGBColor = RGBColor(0x1f, 0x4e, 0x9c);
const AXIS: [RGBColor; 3] = [
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(31, 119, 180),
];
const POINT: [RGBColor; 4] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xff, 0x7f, 0x0e),
];

/// Writes the GIF of the run in `dir` to `out`; returns the number of frames.
pub fn animate(dir: &Path, out: &Path, options: &AnimateOptions) -> Result<usize, Error> {
    let run = RunData::load(dir)?;
    let setup = run.setup.as_ref().ok_or_else(|| {
        Error::invalid(
            "RUN_DIR",
            format!(
                "cannot draw the scene of {}: {}",
                dir.display(),
                run.scenario_note
            ),
        )
    })?;
    if !(options.speed > 0.0 && options.speed.is_finite()) {
        return Err(Error::invalid("speed", "must be a positive number"));
    }
    if !(64..=1000).contains(&options.panel) || !(2..=1000).contains(&options.frames) {
        return Err(Error::invalid(
            "size",
            "the panel is 64–1000 px wide and the GIF has 2–1000 frames",
        ));
    }
    let scene = Scene::of(&run, setup, options.frames).ok_or_else(|| {
        Error::input(
            &dir.join("trajectory.csv"),
            format!(
                "its joints do not match the scenario's {}-joint arm",
                crate::robot::Manipulator::dof(&setup.world.arm)
            ),
        )
    })?;
    crate::plot::ensure_font().map_err(|e| Error::output(out, e.to_string()))?;
    let features = Features::of(&run);
    let (w, h) = (2 * options.panel, options.panel);
    let mut bytes = Vec::new();
    {
        let mut encoder = GifEncoder::new_with_speed(&mut bytes, 10);
        encoder
            .set_repeat(Repeat::Infinite)
            .map_err(|e| Error::output(out, e))?;
        let view = View::new(&scene);
        for (k, frame) in scene.frames.iter().enumerate() {
            let next_t = scene.frames.get(k + 1).map_or(frame.t, |f| f.t);
            // GIF delays are in hundredths of a second; browsers treat < 2 as 10.
            let delay_ms =
                (((next_t - frame.t) / options.speed * 1e3).round() as u32).clamp(20, 2000);
            let mut rgb = vec![255u8; (w * h * 3) as usize];
            {
                let root = BitMapBackend::with_buffer(&mut rgb, (w, h)).into_drawing_area();
                let (left, right) = root.split_horizontally(options.panel);
                draw_scene(&left, &view, &scene, k).map_err(|e| Error::output(out, e))?;
                draw_image(
                    &right,
                    &features,
                    setup.world.camera.image_size,
                    frame.row,
                    frame.t,
                )
                .map_err(|e| Error::output(out, e))?;
                root.present()
                    .map_err(|e| Error::output(out, e.to_string()))?;
            }
            let rgba = RgbaImage::from_fn(w, h, |x, y| {
                let i = ((y * w + x) * 3) as usize;
                image::Rgba([rgb[i], rgb[i + 1], rgb[i + 2], 255])
            });
            encoder
                .encode_frame(Frame::from_parts(
                    rgba,
                    0,
                    0,
                    Delay::from_numer_denom_ms(delay_ms, 1),
                ))
                .map_err(|e| Error::output(out, e))?;
        }
    }
    AtomicFile::write_all_to(out, &bytes)?;
    Ok(scene.frames.len())
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;
type DrawResult = Result<(), String>;

fn err<E: std::fmt::Debug>(e: E) -> String {
    format!("drawing the GIF: {e:?}")
}

/// A fixed orthographic view fitted to every frame of the scene.
struct View {
    centre: [f64; 3],
    radius: f64,
    right: [f64; 3],
    up: [f64; 3],
}

impl View {
    fn new(scene: &Scene) -> Self {
        let mut pts: Vec<[f64; 3]> = vec![scene.fixed.camera.p];
        pts.extend(scene.fixed.frustum);
        for f in &scene.frames {
            pts.extend(f.joints.iter().copied());
            pts.push(f.object.p);
            pts.push(f.desired.p);
        }
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for p in &pts {
            for i in 0..3 {
                lo[i] = lo[i].min(p[i]);
                hi[i] = hi[i].max(p[i]);
            }
        }
        let centre = [0, 1, 2].map(|i| 0.5 * (lo[i] + hi[i]));
        let radius = pts
            .iter()
            .map(|p| {
                (0..3)
                    .map(|i| (p[i] - centre[i]).powi(2))
                    .sum::<f64>()
                    .sqrt()
            })
            .fold(0.0, f64::max)
            .max(1e-3);
        // The report's default views: from above for the planar arm, oblique otherwise.
        let (yaw, pitch) = if scene.fixed.planar {
            (-std::f64::consts::FRAC_PI_2, std::f64::consts::FRAC_PI_2)
        } else {
            (-0.9_f64, 0.45_f64)
        };
        let d = [
            pitch.cos() * yaw.cos(),
            pitch.cos() * yaw.sin(),
            pitch.sin(),
        ];
        let right = [-yaw.sin(), yaw.cos(), 0.0];
        let up = [
            d[1] * right[2] - d[2] * right[1],
            d[2] * right[0] - d[0] * right[2],
            d[0] * right[1] - d[1] * right[0],
        ];
        Self {
            centre,
            radius,
            right,
            up,
        }
    }

    fn project(&self, p: &[f64; 3], size: (u32, u32)) -> (i32, i32) {
        let q = [0, 1, 2].map(|i| p[i] - self.centre[i]);
        let dot = |a: &[f64; 3]| q[0] * a[0] + q[1] * a[1] + q[2] * a[2];
        let s = f64::from(size.0.min(size.1)) / (2.1 * self.radius);
        (
            (f64::from(size.0) / 2.0 + s * dot(&self.right)).round() as i32,
            (f64::from(size.1) / 2.0 - s * dot(&self.up)).round() as i32,
        )
    }
}

fn draw_scene(area: &Area<'_>, view: &View, scene: &Scene, k: usize) -> DrawResult {
    let size = area.dim_in_pixel();
    let frame = &scene.frames[k];
    let p = |x: &[f64; 3]| view.project(x, size);
    let len = 0.12 * view.radius;
    let axes = |f: &Frame3, width: u32, dashed: bool| -> DrawResult {
        for (i, colour) in AXIS.iter().enumerate() {
            let end = [0, 1, 2].map(|j| f.p[j] + len * f.axes[i][j]);
            let pts = vec![p(&f.p), p(&end)];
            let style = colour.stroke_width(width);
            if dashed {
                area.draw(&DashedPathElement::new(pts, 4, 3, style))
                    .map_err(err)?;
            } else {
                area.draw(&PathElement::new(pts, style)).map_err(err)?;
            }
        }
        Ok(())
    };
    // Camera and frustum.
    let cam = &scene.fixed.camera;
    let grey = RGBColor(150, 150, 150);
    for (i, corner) in scene.fixed.frustum.iter().enumerate() {
        let next = &scene.fixed.frustum[(i + 1) % 4];
        area.draw(&PathElement::new(vec![p(&cam.p), p(corner)], grey))
            .map_err(err)?;
        area.draw(&PathElement::new(vec![p(corner), p(next)], grey))
            .map_err(err)?;
    }
    axes(cam, 2, false)?;
    // Target plate and object frame, desired pose.
    let plate: Vec<(i32, i32)> = frame.points.iter().map(p).collect();
    area.draw(&Polygon::new(
        plate.clone(),
        RGBColor(225, 225, 225).filled(),
    ))
    .map_err(err)?;
    for q in &plate {
        area.draw(&Circle::new(*q, 2, RGBColor(90, 90, 90).filled()))
            .map_err(err)?;
    }
    axes(&frame.object, 1, false)?;
    axes(&frame.desired, 1, true)?;
    // Hand path so far, arm, hand frame.
    let path: Vec<(i32, i32)> = scene.frames[..=k].iter().map(|f| p(&f.hand.p)).collect();
    area.draw(&PathElement::new(path, RGBColor(160, 180, 220)))
        .map_err(err)?;
    let arm: Vec<(i32, i32)> = frame.joints.iter().map(p).collect();
    area.draw(&PathElement::new(arm.clone(), ARM.stroke_width(4)))
        .map_err(err)?;
    for q in &arm {
        area.draw(&Circle::new(*q, 3, WHITE.filled()))
            .map_err(err)?;
        area.draw(&Circle::new(*q, 3, ARM.stroke_width(1)))
            .map_err(err)?;
    }
    axes(&frame.hand, 2, false)?;
    let font = ("sans-serif", 13).into_font().color(&INK);
    area.draw(&Text::new(
        format!("t = {:.2} s", frame.t),
        (6, 6),
        font.clone(),
    ))
    .map_err(err)?;
    area.draw(&Text::new(
        "scene (dashed: desired pose)",
        (6, size.1 as i32 - 18),
        ("sans-serif", 11).into_font().color(&INK),
    ))
    .map_err(err)?;
    Ok(())
}

/// The feature columns of a run: `[point][u or v][row]`, empty when not recorded.
struct Features {
    f: Vec<[Vec<f64>; 2]>,
    f_bar: Vec<[Vec<f64>; 2]>,
}

impl Features {
    fn of(run: &RunData) -> Self {
        let get = |prefix: &str| -> Vec<[Vec<f64>; 2]> {
            (1..=4)
                .filter_map(|i| {
                    let u = run.column(&format!("{prefix}{i}_u"))?;
                    let v = run.column(&format!("{prefix}{i}_v"))?;
                    Some([u.to_vec(), v.to_vec()])
                })
                .collect()
        };
        Self {
            f: get("f"),
            f_bar: get("fbar"),
        }
    }
}

fn draw_image(
    area: &Area<'_>,
    features: &Features,
    image_size: [u32; 2],
    row: usize,
    t: f64,
) -> DrawResult {
    let size = area.dim_in_pixel();
    let margin = 10.0;
    let s = ((f64::from(size.0) - 2.0 * margin) / f64::from(image_size[0]))
        .min((f64::from(size.1) - 2.0 * margin - 30.0) / f64::from(image_size[1]));
    let top = margin + 18.0;
    let px = |u: f64, v: f64| -> (i32, i32) {
        (
            (margin + u * s).round() as i32,
            (top + v * s).round() as i32,
        )
    };
    let border = [
        px(0.0, 0.0),
        px(f64::from(image_size[0]), f64::from(image_size[1])),
    ];
    area.draw(&Rectangle::new(border, RGBColor(248, 248, 248).filled()))
        .map_err(err)?;
    area.draw(&Rectangle::new(border, INK.stroke_width(1)))
        .map_err(err)?;
    let inside = |u: f64, v: f64| u.is_finite() && v.is_finite() && u.abs() < 1e5 && v.abs() < 1e5;
    // The plate as seen: the polygon through the true features.
    let plate: Vec<(i32, i32)> = features
        .f
        .iter()
        .filter(|[u, v]| inside(u[row], v[row]))
        .map(|[u, v]| px(u[row], v[row]))
        .collect();
    if plate.len() == 4 {
        area.draw(&Polygon::new(plate, RGBColor(225, 225, 225).filled()))
            .map_err(err)?;
    }
    for (i, [u, v]) in features.f_bar.iter().enumerate() {
        let colour = POINT[i % 4];
        let path: Vec<(i32, i32)> = (0..=row)
            .filter(|&j| inside(u[j], v[j]))
            .map(|j| px(u[j], v[j]))
            .collect();
        area.draw(&DashedPathElement::new(path, 3, 2, colour.stroke_width(1)))
            .map_err(err)?;
        if inside(u[row], v[row]) {
            area.draw(&Circle::new(px(u[row], v[row]), 5, colour.stroke_width(2)))
                .map_err(err)?;
        }
    }
    for (i, [u, v]) in features.f.iter().enumerate() {
        if inside(u[row], v[row]) {
            area.draw(&Circle::new(px(u[row], v[row]), 3, POINT[i % 4].filled()))
                .map_err(err)?;
        }
    }
    area.draw(&Text::new(
        format!("camera image, t = {t:.2} s"),
        (6, 6),
        ("sans-serif", 13).into_font().color(&INK),
    ))
    .map_err(err)?;
    area.draw(&Text::new(
        "● f (true)   ○ observer's prediction, dashed: its path",
        (6, size.1 as i32 - 18),
        ("sans-serif", 11).into_font().color(&INK),
    ))
    .map_err(err)?;
    Ok(())
}
