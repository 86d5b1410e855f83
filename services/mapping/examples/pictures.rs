//! Writes the pictures of one simulated frame into a directory, for a person to look at:
//!
//! ```text
//! cargo run -p mapping --release --example pictures -- [SCENE] [OUT_DIR] [T_S]
//! ```
//!
//! `SCENE` is a name under `services/mapping/tests/scenes` (default `two-gaps-110-070`) or
//! a path to a scenario file; `OUT_DIR` defaults to `target/pictures/SCENE`. The frame is
//! the capture renderer's ground-truth disparity, encoded to u16 Q4 as on the wire and
//! mapped with the default configuration. Written: `left.png`, `disparity.png` (grey, near
//! is bright; the snapshot command uses the stereo crate's Turbo colour map instead),
//! `front.png`, `side.png`, `map.png` and `sheet.png`.

use std::path::{Path, PathBuf};

use anyhow::Context;
use capture::render::{CameraModel, CameraMount, ChairPose, Renderer};
use capture::scenario::load_scenario;
use ipc_types::DistanceMap;
use mapping::pictures::{self, ChairFootprint, Panel, PictureStyle, RgbImage};
use mapping::{DisparityView, Mapper, MappingConfig};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let scene = args.first().map_or("two-gaps-110-070", String::as_str);
    let path = if scene.ends_with(".toml") {
        PathBuf::from(scene)
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/scenes")
            .join(format!("{scene}.toml"))
    };
    let name = path
        .file_stem()
        .map_or_else(|| scene.to_owned(), |s| s.to_string_lossy().into_owned());
    let out_dir = args.get(1).map_or_else(
        || PathBuf::from("target/pictures").join(&name),
        PathBuf::from,
    );
    let t_s: f64 = match args.get(2) {
        Some(s) => s.parse().with_context(|| format!("time {s:?}"))?,
        None => 0.0,
    };
    std::fs::create_dir_all(&out_dir).with_context(|| format!("{}", out_dir.display()))?;

    let scenario = load_scenario(&path).with_context(|| format!("{}", path.display()))?;
    let camera = CameraModel::default();
    let renderer = Renderer::new(camera, CameraMount::default())?;
    let c = *renderer.camera();
    let pose = ChairPose {
        x_m: scenario.start.x_m,
        y_m: scenario.start.y_m,
        yaw_rad: scenario.start.yaw_rad,
    };
    let mut left = vec![0u8; c.rgb_len()];
    let mut right = vec![0u8; c.rgb_len()];
    renderer.render_into(&scenario, pose, t_s, &mut left, &mut right)?;
    let n = c.pixel_count();
    let (mut disp, mut depth) = (vec![0.0f32; n], vec![0.0f32; n]);
    renderer.ground_truth_into(&scenario, pose, t_s, &mut disp, &mut depth)?;
    let q4: Vec<u16> = disp
        .iter()
        .map(|&d| {
            if d.is_finite() && d >= 0.0 {
                (d * 16.0).round().min(65534.0) as u16
            } else {
                u16::MAX
            }
        })
        .collect();
    let geometry = c.stereo_geometry();
    let cfg = MappingConfig::default();
    let chair = ChairFootprint::from_config(&cfg);
    let mut mapper = Mapper::new(cfg, c.width_px, c.height_px)?;
    let mut map = Box::new(DistanceMap::default());
    let stats = mapper.process_into(
        DisparityView::q4(&q4, c.width_px, c.height_px, geometry),
        &mut map,
    )?;
    println!("{name}: {stats:?}");
    for (i, f) in pictures::freespaces(&map).iter().enumerate() {
        println!("  {}", pictures::freespace_label(i, f));
    }

    let left_img = RgbImage::from_raw(c.width_px, c.height_px, left)
        .context("left image has the wrong size")?;
    let max_d = disp
        .iter()
        .copied()
        .filter(|d| d.is_finite())
        .fold(1.0f32, f32::max);
    let disp_img = RgbImage::from_fn(c.width_px, c.height_px, |u, v| {
        let d = disp[(v * c.width_px + u) as usize];
        let g = if d.is_finite() {
            (d / max_d * 255.0).clamp(0.0, 255.0) as u8
        } else {
            0
        };
        image::Rgb([g, g, g])
    });
    let style = PictureStyle::default();
    let fs = pictures::freespaces(&map);
    let front = pictures::front_view(mapper.points(), fs, &chair, &Default::default(), &style)?;
    let side = pictures::side_view(
        mapper.points(),
        &chair,
        &pictures::SideView::for_chair(&chair),
        &style,
    )?;
    let top = pictures::distance_map_view(&map, &chair, &Default::default(), &style)?;
    let sheet = pictures::contact_sheet(
        &format!("{name}, t = {t_s:.2} s"),
        &[
            Panel {
                title: "left image",
                image: &left_img,
            },
            Panel {
                title: "disparity (grey, near is bright)",
                image: &disp_img,
            },
            Panel {
                title: "3D point map, front",
                image: &front,
            },
            Panel {
                title: "3D point map, right side",
                image: &side,
            },
            Panel {
                title: "2D distance map",
                image: &top,
            },
        ],
        &Default::default(),
    )?;
    for (file, img) in [
        ("left.png", &left_img),
        ("disparity.png", &disp_img),
        ("front.png", &front),
        ("side.png", &side),
        ("map.png", &top),
        ("sheet.png", &sheet),
    ] {
        let p = out_dir.join(file);
        img.save(&p).with_context(|| format!("{}", p.display()))?;
    }
    println!("wrote {}", out_dir.display());
    Ok(())
}
