//! Tests of the renderer's looks: the bytes of before without a look, plain surfaces,
//! light, glossy reflections, sunlight, the camera's gain, vignetting, noise and motion
//! blur, and the frame API.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use super::*;
use crate::scenario::parse_scenario;

fn scenario(text: &str) -> Scenario {
    parse_scenario(
        &format!("[scenario]\nname = \"look-test\"\n{text}"),
        "look-test",
    )
    .unwrap()
}

fn render(r: &Renderer, s: &Scenario, pose: ChairPose, t: f64) -> (Vec<u8>, Vec<u8>) {
    let n = r.camera().rgb_len();
    let (mut left, mut right) = (vec![0; n], vec![0; n]);
    r.render_into(s, pose, t, &mut left, &mut right).unwrap();
    (left, right)
}

fn render_frame(r: &Renderer, s: &Scenario, frame: &FrameInput) -> (Vec<u8>, Vec<u8>) {
    let n = r.camera().rgb_len();
    let (mut left, mut right) = (vec![0; n], vec![0; n]);
    let mut scratch = RenderScratch::new(r.camera());
    r.render_frame_into(s, frame, &mut left, &mut right, &mut scratch)
        .unwrap();
    (left, right)
}

fn default_renderer() -> Renderer {
    Renderer::new(CameraModel::default(), CameraMount::default()).unwrap()
}

/// A level camera (no pitch) at the base origin: a wall across x is fronto-parallel.
fn level_renderer() -> Renderer {
    let mount = CameraMount {
        pitch_down_rad: 0.0,
        forward_m: 0.0,
        ..CameraMount::default()
    };
    Renderer::new(CameraModel::default(), mount).unwrap()
}

fn px(img: &[u8], u: usize, v: usize) -> [u8; 3] {
    let i = (v * 640 + u) * 3;
    [img[i], img[i + 1], img[i + 2]]
}

fn fnv(bytes: &[u8]) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Every kind of item, for the checksums of before.
const GOLDEN_WORLD: &str = r#"
[world]
floor_texture_seed = 7
[[world.walls]]
from = [-1, 1.2]
to = [9, 1.2]
[[world.walls]]
from = [-1, -1.2]
to = [9, -1.2]
texture_seed = 42
[[world.boxes]]
centre = [3, 0.6]
size_m = [0.5, 0.4, 0.9]
yaw_rad = 0.4
[[world.boxes]]
centre = [2.2, -0.7]
size_m = [0.6, 0.6, 0.6]
z_bottom_m = 0.3
[[world.bars]]
from = [4, -1]
to = [4, 1]
height_m = 1.3
[[world.doors]]
centre = [6, 0]
opening_width_m = 0.9
wall_width_m = 2.4
[[world.drops]]
min = [7, -1.2]
max = [9, 1.2]
depth_m = 0.15
[[world.movers]]
size_m = [0.5, 0.4, 1.7]
from = [5, 1]
to = [5, -1]
speed_mps = 0.5
"#;

/// FNV-1a of (left, right) of the golden world at pose (0.2, 0.1, 0.07), t = 2 s, rendered
/// by the code before looks existed (commit 12d1c1f): ideal and raw rig, sky and ceiling.
const GOLDEN: [(&str, bool, u64, u64); 4] = [
    ("ideal", false, 0x6db6_58a9_617e_ef25, 0xd4e8_5bed_04cc_eab7),
    ("raw", false, 0x0217_d0b0_c095_92f6, 0x08e7_9524_d9fb_668f),
    ("ideal", true, 0x40cd_f08c_8bcd_2bb8, 0x7af4_0bcc_d041_88b1),
    ("raw", true, 0x9ee9_b5b1_b2e5_8bc5, 0xf6aa_cee7_ab9c_4d2e),
];

fn golden_renderers() -> [(&'static str, Renderer); 2] {
    let raw = default_renderer()
        .with_raw_optics(RawOptics {
            left_lens: LensModel {
                k1: -0.05,
                k2: 0.01,
                p1: 0.001,
                p2: -0.001,
                k3: 0.0,
            },
            right_lens: LensModel::default(),
            right_rotation_rad: [0.002, -0.003, 0.004],
        })
        .unwrap();
    [("ideal", default_renderer()), ("raw", raw)]
}

fn check_golden(extra: &str, frame_api: bool) {
    let pose = ChairPose {
        x_m: 0.2,
        y_m: 0.1,
        yaw_rad: 0.07,
    };
    for (name, r) in golden_renderers() {
        for isa in [ShadeIsa::Portable, ShadeIsa::Avx2] {
            let r = r.clone().with_shade_isa(isa);
            for &(g_name, ceiling, want_l, want_r) in &GOLDEN {
                if g_name != name {
                    continue;
                }
                let world = if ceiling {
                    GOLDEN_WORLD.replace("[world]\n", "[world]\nceiling_height_m = 2.6\n")
                } else {
                    GOLDEN_WORLD.to_string()
                };
                let s = scenario(&format!("{extra}\n{world}"));
                let (l, rr) = if frame_api {
                    let frame = FrameInput {
                        pose,
                        t_s: 2.0,
                        speed_mps: 0.8,
                        yaw_rate_radps: -0.4,
                    };
                    render_frame(&r, &s, &frame)
                } else {
                    render(&r, &s, pose, 2.0)
                };
                assert_eq!(
                    (fnv(&l), fnv(&rr)),
                    (want_l, want_r),
                    "{name} ceiling {ceiling} {isa:?} look {extra:?}"
                );
            }
        }
    }
}

#[test]
fn a_scenario_without_a_look_renders_the_bytes_of_before() {
    check_golden("", false);
    // the frame API of a moving chair too: the textured look has no exposure time
    check_golden("", true);
}

#[test]
fn contrast_one_and_the_default_values_written_out_render_the_bytes_of_before() {
    let explicit = r#"
[look]
preset = "textured"
seed = 99
[look.surfaces]
floor = { contrast = 1.0, scale = 1.0, material = "matte" }
walls = { contrast = 1.0 }
boxes = { contrast = 1.0, scale = 1.0 }
bars = { contrast = 1.0 }
doors = { contrast = 1.0 }
drops = { contrast = 1.0 }
movers = { contrast = 1.0 }
ceiling = { contrast = 1.0 }
[look.light]
ambient = 0.5
directional = 0.5
[look.camera]
exposure_gain = 1.0
read_noise_dn = 0.0
shot_noise = 0.0
gain_variation = 0.0
right_gain_ratio = 1.0
vignetting = 0.0
exposure_s = 0.0
"#;
    check_golden(explicit, false);
}

#[test]
fn a_plain_wall_varies_only_by_shading() {
    let r = level_renderer();
    let s = scenario(
        "[look.light]\ndirection = [-1, -0.3, 0.5]\n\
         [look.surfaces]\nwalls = { contrast = 0.0 }\nboxes = { contrast = 0.0 }\n\
         [[world.walls]]\nfrom = [3.05, -20]\nto = [3.05, 20]\nheight_m = 10\n\
         [[world.boxes]]\ncentre = [2.0, 0.9]\nsize_m = [0.4, 0.4, 3]\nyaw_rad = 0.6\n",
    );
    let (left, right) = render(&r, &s, ChairPose::default(), 0.0);
    let (_, depth) = {
        let n = r.camera().pixel_count();
        let (mut d, mut z) = (vec![0.0; n], vec![0.0; n]);
        r.ground_truth_into(&s, ChairPose::default(), 0.0, &mut d, &mut z)
            .unwrap();
        (d, z)
    };
    // every wall pixel (depth 3 m, fronto-parallel) has the same colour within 1 DN
    let mut wall = Vec::new();
    for (i, z) in depth.iter().enumerate() {
        if (z - 3.0).abs() < 1e-3 {
            wall.push([left[3 * i], left[3 * i + 1], left[3 * i + 2]]);
        }
    }
    assert!(wall.len() > 100_000, "{}", wall.len());
    for c in 0..3 {
        let (lo, hi) = wall
            .iter()
            .fold((255, 0), |(lo, hi), p| (p[c].min(lo), p[c].max(hi)));
        assert!(hi - lo <= 1, "channel {c}: {lo}..={hi}");
    }
    // the turned box shows two faces at two shadings, each flat: a row across it
    let row: Vec<[u8; 3]> = (0..640)
        .filter(|&u| {
            let z = depth[240 * 640 + u];
            z < 2.5 && z.is_finite()
        })
        .map(|u| px(&left, u, 240))
        .collect();
    let mut shades: Vec<[u8; 3]> = row.clone();
    shades.sort_unstable();
    shades.dedup_by(|a, b| a.iter().zip(b.iter()).all(|(x, y)| x.abs_diff(*y) <= 1));
    assert_eq!(shades.len(), 2, "{shades:?}");
    // and the right image agrees on the flat colours
    assert_eq!(px(&left, 320, 100), px(&right, 320, 100));
    // the same wall fully textured is not flat
    let textured =
        scenario("[[world.walls]]\nfrom = [3.05, -20]\nto = [3.05, 20]\nheight_m = 10\n");
    let (tl, _) = render(&r, &textured, ChairPose::default(), 0.0);
    let distinct: std::collections::HashSet<[u8; 3]> = (0..640).map(|u| px(&tl, u, 100)).collect();
    assert!(distinct.len() > 100, "{}", distinct.len());
}

#[test]
fn the_light_fields_set_ambient_and_lambert_shading() {
    let r = level_renderer();
    let s = scenario(
        "[look.light]\nambient = 0.2\ndirectional = 0.6\ndirection = [0, 0, 3]\n\
         [look.surfaces]\nfloor = { contrast = 0.0, tint = [0.5, 0.5, 0.5] }\n\
         walls = { contrast = 0.0, tint = [0.5, 0.5, 0.5] }\n\
         [[world.walls]]\nfrom = [4.05, -20]\nto = [4.05, 20]\n",
    );
    let (left, _) = render(&r, &s, ChairPose::default(), 0.0);
    // the floor faces the light: 0.5 * 0.62 * (0.2 + 0.6) * 255 = 63.2
    assert_eq!(px(&left, 320, 470), [63; 3]);
    // the wall is edge-on to it: ambient only, 0.5 * 0.62 * 0.2 * 255 = 15.8
    assert_eq!(px(&left, 320, 200), [16; 3]);
}

/// The glossy-floor room: a dark plain wall 6 m ahead with a window on it, the floor
/// plain grey, `material` given.
fn window_room(floor_material: &str) -> Scenario {
    scenario(&format!(
        "[look.surfaces]\nfloor = {{ contrast = 0.0, tint = [0.5, 0.5, 0.5], material = \"{floor_material}\" }}\n\
         walls = {{ contrast = 0.0, tint = [0.2, 0.2, 0.2] }}\n\
         [[world.walls]]\nfrom = [6.05, -20]\nto = [6.05, 20]\n\
         [[world.windows]]\nfrom = [6.0, -1.0]\nto = [6.0, 1.0]\nbottom_m = 0.5\ntop_m = 2.0\n"
    ))
}

/// The first and last column of row `v` brighter than the plain floor by 30 DN.
fn bright_run(img: &[u8], v: usize, base: u8) -> Option<(usize, usize)> {
    let cols: Vec<usize> = (0..640)
        .filter(|&u| px(img, u, v)[0] > base.saturating_add(30))
        .collect();
    Some((*cols.first()?, *cols.last()?))
}

#[test]
fn the_glossy_floor_mirrors_the_window_at_the_windows_disparity_not_the_floors() {
    let r = default_renderer();
    let pose = ChairPose::default();
    let matte = window_room("matte");
    let glossy = window_room("glossy");
    let (ml, _) = render(&r, &matte, pose, 0.0);
    let (gl, gr) = render(&r, &glossy, pose, 0.0);
    // the window itself is drawn, saturated, on the wall (rows above the horizon)
    let window_row = (0..240).find(|&v| px(&ml, 320, v) == [255; 3]);
    assert!(window_row.is_some(), "no window drawn");
    let v = 340;
    let base = px(&ml, 20, v)[0];
    assert!(
        bright_run(&ml, v, base).is_none(),
        "a matte floor mirrors nothing"
    );
    let (l0, l1) = bright_run(&gl, v, base).unwrap();
    let (r0, r1) = bright_run(&gr, v, base).unwrap();
    // the reflection's shift between the views
    let shift = 0.5 * ((l0 + l1) as f64 - (r0 + r1) as f64);
    let n = r.camera().pixel_count();
    let (mut disp, mut depth) = (vec![0.0; n], vec![0.0; n]);
    r.ground_truth_into(&glossy, pose, 0.0, &mut disp, &mut depth)
        .unwrap();
    let floor_disparity = f64::from(disp[v * 640 + (l0 + l1) / 2]);
    // the mirror image lies beyond the floor, as far as the window: its disparity is that
    // of the window's mirror point (about 9-10 px here), far from the floor's (about 22)
    assert!(
        shift > 3.0 && shift < floor_disparity - 5.0,
        "reflection shift {shift} px, floor disparity {floor_disparity} px"
    );
    // the mirror point of the run's centre: the window plane at x = 6, z mirrored
    let mount = CameraMount::default();
    let cam_x = 6.0 - mount.forward_m;
    let ray_b = (v as f64 - 240.0) / 493.0;
    let (s, c) = mount.pitch_down_rad.sin_cos();
    // depth along the optical axis of the point at horizontal distance cam_x along this
    // row's ray: Z = cam_x / (c - b s)
    let z = cam_x / (c - ray_b * s);
    let want = 493.0 * 0.12 / z;
    assert!((shift - want).abs() < 1.5, "shift {shift} vs mirror {want}");
}

#[test]
fn the_sun_patch_covers_exactly_the_windows_projection_on_the_floor() {
    let r = default_renderer();
    let sun = [0.3, 1.0, 0.8];
    let text = |strength: f64| {
        format!(
            "[look.surfaces]\nfloor = {{ contrast = 0.0, tint = [0.5, 0.5, 0.5] }}\n\
             [[world.walls]]\nfrom = [-1, 1.5]\nto = [9, 1.5]\n\
             [[world.windows]]\nfrom = [2, 1.45]\nto = [4, 1.45]\nbottom_m = 0.5\ntop_m = 1.5\n\
             sun = [{}, {}, {}]\nsun_strength = {strength}\n",
            sun[0], sun[1], sun[2]
        )
    };
    let lit = scenario(&text(1.0));
    let unlit = scenario(&text(0.0));
    let pose = ChairPose::default();
    let (a, _) = render(&r, &lit, pose, 0.0);
    let (b, _) = render(&r, &unlit, pose, 0.0);
    // the floor point of each pixel, from the renderer's own rays
    let view = r.view(&lit, &lit.look(), pose, 0.0, 0);
    let n: f64 = sun[0] * sun[0] + sun[1] * sun[1] + sun[2] * sun[2];
    let sun_unit = sun.map(|x: f64| x / n.sqrt());
    // whether the ray from floor point (x, y) towards the sun passes through the window
    // rectangle grown by `margin` metres
    let through = |x: f64, y: f64, margin: f64| {
        let s = (1.45 - y) / sun_unit[1];
        let (qx, qz) = (x + s * sun_unit[0], s * sun_unit[2]);
        s > 0.0
            && qx >= 2.0 - margin
            && qx <= 4.0 + margin
            && qz >= 0.5 - margin
            && qz <= 1.5 + margin
    };
    let (mut inside, mut checked) = (0, 0);
    for v in 0..480 {
        let [bx, bz] = r.row_xz[v];
        let mut cand = [0u16; MAX_OBSTACLES];
        let n_cand = view.row_candidates(v as i32, &mut cand);
        for u in 0..640 {
            let d = view.ray(bx, r.col_y[u], bz);
            let (t, surface) = view.trace(&cand[..n_cand], u as i32, d);
            if surface != Surface::Floor {
                continue;
            }
            let (x, y) = (view.origin[0] + t * d[0], view.origin[1] + t * d[1]);
            let brighter = px(&a, u, v)[0] > px(&b, u, v)[0];
            let same = px(&a, u, v) == px(&b, u, v);
            if through(x, y, -0.005) {
                assert!(brighter, "({u},{v}) at ({x:.3},{y:.3}) is in the patch");
                inside += 1;
            } else if !through(x, y, 0.005) {
                assert!(same, "({u},{v}) at ({x:.3},{y:.3}) is outside the patch");
            }
            checked += 1;
        }
    }
    assert!(inside > 5000 && checked > 100_000, "{inside} of {checked}");
    // the floor is lit by 0.5 * 0.62 * (n . sun) * 255 more
    let want = 0.5 * 0.62 * sun_unit[2] * 255.0;
    let (u, v) = (0..480)
        .flat_map(|v| (0..640).map(move |u| (u, v)))
        .find(|&(u, v)| i32::from(px(&a, u, v)[0]) > i32::from(px(&b, u, v)[0]) + 10)
        .unwrap();
    let gain = f64::from(px(&a, u, v)[0]) - f64::from(px(&b, u, v)[0]);
    assert!((gain - want).abs() <= 1.0, "{gain} vs {want}");
}

/// A wall 1 m ahead that fills a level camera's image, in `look` (TOML lines).
fn wall_scene(look: &str) -> Scenario {
    scenario(&format!(
        "{look}\n[[world.walls]]\nfrom = [1.05, -30]\nto = [1.05, 30]\nheight_m = 30\n"
    ))
}

/// The noise of an image against its noiseless twin: mean and variance per channel value.
fn noise_stats(noisy: &[u8], clean: &[u8]) -> (f64, f64, f64) {
    let (mut s1, mut s2, mut level) = (0.0, 0.0, 0.0);
    for (a, b) in noisy.iter().zip(clean) {
        let e = f64::from(*a) - f64::from(*b);
        s1 += e;
        s2 += e * e;
        level += f64::from(*b);
    }
    let n = noisy.len() as f64;
    (s1 / n, s2 / n - (s1 / n) * (s1 / n), level / n)
}

#[test]
fn the_noise_has_the_models_standard_deviation_and_dim_scenes_are_noisier() {
    let r = level_renderer();
    let surface = "[look.surfaces]\nwalls = { contrast = 0.0, tint = [0.8, 0.8, 0.8] }\n";
    // bright: full light, gain 1; dim: a quarter of the light, gain 4 (the same level)
    let mut stds = Vec::new();
    for (light, gain) in [(1.0, 1.0), (0.25, 4.0)] {
        let lights = format!(
            "[look.light]\nambient = {light}\ndirectional = 0.0\n{surface}[look.camera]\nexposure_gain = {gain}\n"
        );
        let clean = wall_scene(&format!("[look]\nseed = 5\n{lights}"));
        let noisy = wall_scene(&format!(
            "[look]\nseed = 5\n{lights}read_noise_dn = 2.0\nshot_noise = 0.05\n"
        ));
        let (cl, cr) = render(&r, &clean, ChairPose::default(), 1.0);
        let (nl, nr) = render(&r, &noisy, ChairPose::default(), 1.0);
        assert!(cl.iter().all(|&b| b == cl[0]), "the clean wall is flat");
        for (noisy, clean) in [(&nl, &cl), (&nr, &cr)] {
            let (mean, var, level) = noise_stats(noisy, clean);
            // read + shot at the gain, plus the rounding to integers
            let model = 2.0f64 * 2.0 + 0.05 * gain * level + 1.0 / 12.0;
            assert!(mean.abs() < 0.02, "mean {mean}");
            let (sd, want) = (var.sqrt(), model.sqrt());
            assert!(
                (sd / want - 1.0).abs() < 0.03,
                "sd {sd} vs model {want} at level {level}"
            );
            stds.push(sd);
        }
        assert!((f64::from(cl[0]) - 126.0).abs() < 2.0, "level {}", cl[0]);
    }
    assert!(stds[2] > 1.3 * stds[0], "{stds:?}");
}

#[test]
fn the_noise_is_deterministic_per_seed_and_time_and_differs_by_camera_and_frame() {
    let r = level_renderer();
    let look = |seed: u64, read: f64| {
        wall_scene(&format!(
            "[look]\nseed = {seed}\n[look.surfaces]\nwalls = {{ contrast = 0.0 }}\n\
             [look.camera]\nread_noise_dn = {read}\n"
        ))
    };
    let clean = render(&r, &look(1, 0.0), ChairPose::default(), 2.0);
    let a = render(&r, &look(1, 3.0), ChairPose::default(), 2.0);
    let again = render(&r, &look(1, 3.0), ChairPose::default(), 2.0);
    let later = render(&r, &look(1, 3.0), ChairPose::default(), 2.0 + 1.0 / 15.0);
    let other_seed = render(&r, &look(2, 3.0), ChairPose::default(), 2.0);
    assert_eq!(a, again, "the same seed and time give the same noise");
    let noise = |img: &[u8], clean: &[u8]| -> Vec<f64> {
        img.iter()
            .zip(clean)
            .map(|(x, y)| f64::from(*x) - f64::from(*y))
            .collect()
    };
    let corr = |x: &[f64], y: &[f64]| {
        let n = x.len() as f64;
        let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
        let (mut sxy, mut sxx, mut syy) = (0.0, 0.0, 0.0);
        for (a, b) in x.iter().zip(y) {
            sxy += (a - mx) * (b - my);
            sxx += (a - mx) * (a - mx);
            syy += (b - my) * (b - my);
        }
        sxy / (sxx * syy).sqrt()
    };
    let left = noise(&a.0, &clean.0);
    let right = noise(&a.1, &clean.1);
    let next = noise(&later.0, &clean.0);
    let seeded = noise(&other_seed.0, &clean.0);
    for (what, other) in [("right", &right), ("next frame", &next), ("seed", &seeded)] {
        let c = corr(&left, other);
        assert!(c.abs() < 0.01, "left vs {what}: correlation {c}");
    }
    // and it is noise at all
    let sd = (left.iter().map(|e| e * e).sum::<f64>() / left.len() as f64).sqrt();
    assert!((sd - 3.0).abs() < 0.15, "{sd}");
    // neighbouring pixels and channels are independent too
    let c = corr(&left[..left.len() - 3], &left[3..]);
    assert!(c.abs() < 0.01, "neighbours {c}");
    let c = corr(&left[..left.len() - 1], &left[1..]);
    assert!(c.abs() < 0.01, "channels {c}");
}

#[test]
fn vignetting_darkens_the_corners_by_its_share() {
    let r = level_renderer();
    let s = wall_scene(
        "[look.light]\nambient = 1.0\ndirectional = 0.0\n\
         [look.surfaces]\nwalls = { contrast = 0.0, tint = [0.95, 0.95, 0.95] }\n\
         [look.camera]\nvignetting = 0.3\n",
    );
    let (left, right) = render(&r, &s, ChairPose::default(), 0.0);
    let centre = f64::from(px(&left, 320, 240)[0]);
    assert!((centre - 150.0).abs() < 1.0, "{centre}");
    // (0, 0) is the corner farthest from the principal point (320, 240): exactly 30 % less
    let corner = f64::from(px(&left, 0, 0)[0]);
    assert!((corner / centre - 0.7).abs() < 0.005, "{corner} / {centre}");
    for (u, v) in [(639, 0), (0, 479), (639, 479)] {
        let c = f64::from(px(&left, u, v)[0]) / centre;
        assert!(c > 0.69 && c < 0.72, "({u},{v}) {c}");
    }
    // the light falls off smoothly towards the edges, the same in both cameras
    let mid = f64::from(px(&left, 0, 240)[0]) / centre;
    assert!(mid > 0.72 && mid < 0.85, "{mid}");
    assert_eq!(px(&left, 0, 0), px(&right, 0, 0));
}

#[test]
fn the_right_camera_gain_ratio_and_the_exposure_gain_scale_the_images() {
    let r = level_renderer();
    let s = wall_scene(
        "[look.light]\nambient = 1.0\ndirectional = 0.0\n\
         [look.surfaces]\nwalls = { contrast = 0.0, tint = [0.6, 0.6, 0.6] }\n\
         [look.camera]\nexposure_gain = 1.5\nright_gain_ratio = 0.8\n",
    );
    let (left, right) = render(&r, &s, ChairPose::default(), 0.0);
    // 0.6 * 0.62 * 255 = 94.9, times 1.5 = 142.3, times 0.8 = 113.8
    assert_eq!(px(&left, 320, 240), [142; 3]);
    assert_eq!(px(&right, 320, 240), [114; 3]);
}

#[test]
fn the_auto_exposure_drifts_the_brightness_between_frames() {
    let r = level_renderer();
    let s = wall_scene(
        "[look]\nseed = 3\n[look.light]\nambient = 1.0\ndirectional = 0.0\n\
         [look.surfaces]\nwalls = { contrast = 0.0, tint = [0.6, 0.6, 0.6] }\n\
         [look.camera]\ngain_variation = 0.2\ngain_period_s = 4\n",
    );
    let look = s.look();
    let levels: Vec<u8> = (0..40)
        .map(|k| {
            let t = f64::from(k) * 0.1;
            let (l, _) = render(&r, &s, ChairPose::default(), t);
            let want = 0.6 * 0.62 * 255.0 * look.camera.gain_at(look.seed, t, 0);
            assert!(
                (f64::from(l[0]) - want).abs() <= 0.51,
                "t {t}: {} vs {want}",
                l[0]
            );
            l[0]
        })
        .collect();
    let (lo, hi) = (levels.iter().min().unwrap(), levels.iter().max().unwrap());
    assert!(hi - lo > 15, "{lo}..={hi}");
}

/// A level camera at the base origin facing two plain halves of a wall 4 m ahead: dark
/// on the left of the image (y > 0), bright on the right, the edge at the image centre.
fn edge_scene(exposure_s: f64) -> Scenario {
    scenario(&format!(
        "[look.light]\nambient = 1.0\ndirectional = 0.0\n[look.camera]\nexposure_s = {exposure_s}\n\
         [[world.boxes]]\ncentre = [4.05, 5]\nsize_m = [0.1, 10, 10]\nsurface = {{ contrast = 0.0, tint = [0.2, 0.2, 0.2] }}\n\
         [[world.boxes]]\ncentre = [4.05, -5]\nsize_m = [0.1, 10, 10]\nsurface = {{ contrast = 0.0, tint = [0.9, 0.9, 0.9] }}\n"
    ))
}

#[test]
fn motion_blur_without_motion_is_the_identity() {
    let r = default_renderer();
    let s = scenario(&format!(
        "[look]\npreset = \"realistic\"\n[look.camera]\nexposure_s = 0.02\n{GOLDEN_WORLD}"
    ));
    let pose = ChairPose {
        x_m: 0.2,
        y_m: 0.1,
        yaw_rad: 0.07,
    };
    let still = render(&r, &s, pose, 2.0);
    let frame = FrameInput::standing(pose, 2.0);
    assert_eq!(render_frame(&r, &s, &frame), still);
    // with motion, an exposure of 0 is the identity too
    let moving = FrameInput {
        speed_mps: 1.0,
        yaw_rate_radps: 0.5,
        ..frame
    };
    let mut no_exposure = s.clone();
    no_exposure.look_spec.camera.exposure_s = Some(0.0);
    assert_eq!(
        render_frame(&r, &no_exposure, &moving),
        render(&r, &no_exposure, pose, 2.0)
    );
    // and with it, the frame is blurred
    assert_ne!(render_frame(&r, &s, &moving), still);
}

#[test]
fn a_turn_blurs_a_vertical_edge_over_fx_times_the_yaw_rate_times_the_exposure() {
    let r = level_renderer();
    for (w, exposure) in [(1.0, 0.02), (0.5, 0.016), (-0.8, 0.01)] {
        let s = edge_scene(exposure);
        let frame = FrameInput {
            yaw_rate_radps: w,
            ..FrameInput::default()
        };
        let (sharp, _) = render(&r, &s, ChairPose::default(), 0.0);
        let (blurred, right) = render_frame(&r, &s, &frame);
        let (dark, bright) = (px(&sharp, 100, 240)[0], px(&sharp, 540, 240)[0]);
        assert!(bright > dark + 100, "{dark} {bright}");
        let ramp = |img: &[u8]| {
            (0..640)
                .filter(|&u| {
                    let p = px(img, u, 240)[0];
                    p > dark + 2 && p + 2 < bright
                })
                .count() as f64
        };
        assert!(ramp(&sharp) <= 1.0);
        let want = 493.0 * w.abs() * exposure;
        let got = ramp(&blurred);
        assert!(
            (got - want).abs() <= 2.0,
            "w {w}: ramp {got} px, fx w T {want} px"
        );
        // both cameras blur alike
        assert!((ramp(&right) - got).abs() <= 1.0);
        // far from the edge nothing changes
        assert_eq!(px(&blurred, 100, 240), px(&sharp, 100, 240));
    }
}

#[test]
fn strips_then_finish_give_the_whole_frame() {
    let r = default_renderer();
    let s = scenario(&format!(
        "[look]\npreset = \"dim\"\nseed = 4\n[look.camera]\nexposure_s = 0.02\n{GOLDEN_WORLD}"
    ));
    let frame = FrameInput {
        pose: ChairPose {
            x_m: 0.2,
            y_m: 0.1,
            yaw_rad: 0.07,
        },
        t_s: 1.5,
        speed_mps: 0.9,
        yaw_rate_radps: 0.3,
    };
    let whole = render_frame(&r, &s, &frame);
    let n = r.camera().rgb_len();
    let (mut left, mut right) = (vec![0; n], vec![0; n]);
    let mut scratch = RenderScratch::new(r.camera());
    for start in (0..480).step_by(120) {
        r.render_rows_into_scratch(
            &s,
            &frame,
            start..start + 120,
            &mut left,
            &mut right,
            &mut scratch,
        )
        .unwrap();
    }
    r.finish_frame(&s, &frame, &mut left, &mut right, &mut scratch)
        .unwrap();
    assert!(whole == (left, right));
    // the depth kept is the trace's: finite on the floor, the sky's far depth above
    assert!((scratch.depth_m(0)[470 * 640 + 320] - 1.6).abs() < 0.3);
    // without a scratch, strips of render_rows_into give render_into's noisy frame
    let still = render(&r, &s, frame.pose, frame.t_s);
    let (mut left, mut right) = (vec![0; n], vec![0; n]);
    for start in (0..480).step_by(160) {
        r.render_rows_into(
            &s,
            frame.pose,
            frame.t_s,
            start..start + 160,
            &mut left,
            &mut right,
        )
        .unwrap();
    }
    assert!(still == (left, right));
    // a scratch of another size is refused
    let mut small = RenderScratch::new(&CameraModel {
        width_px: 320,
        ..CameraModel::default()
    });
    let (mut left, mut right) = (vec![0; n], vec![0; n]);
    let err = r
        .render_frame_into(&s, &frame, &mut left, &mut right, &mut small)
        .unwrap_err();
    assert!(
        matches!(
            err,
            RenderError::BufferSize {
                buffer: "scratch",
                ..
            }
        ),
        "{err}"
    );
    let bad = FrameInput {
        speed_mps: f64::NAN,
        ..frame
    };
    let err = r
        .render_frame_into(&s, &bad, &mut left, &mut right, &mut scratch)
        .unwrap_err();
    assert!(
        matches!(
            err,
            RenderError::NonFinite {
                what: "speed_mps",
                ..
            }
        ),
        "{err}"
    );
}

#[test]
fn the_ground_truth_does_not_see_the_look_or_the_windows() {
    let r = default_renderer();
    let plain = scenario(GOLDEN_WORLD);
    let looked = scenario(&format!(
        "[look]\npreset = \"plain\"\n{GOLDEN_WORLD}\n\
         [[world.windows]]\nfrom = [5, 1.14]\nto = [8, 1.14]\nbottom_m = 0.5\ntop_m = 2\n"
    ));
    let pose = ChairPose {
        x_m: 0.2,
        y_m: 0.1,
        yaw_rad: 0.3,
    };
    let gt = |s: &Scenario| {
        let n = r.camera().pixel_count();
        let (mut d, mut z) = (vec![0.0; n], vec![0.0; n]);
        r.ground_truth_into(s, pose, 2.0, &mut d, &mut z).unwrap();
        (d, z)
    };
    let (a, b) = (gt(&plain), gt(&looked));
    assert!(a
        .0
        .iter()
        .zip(&b.0)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    assert!(a
        .1
        .iter()
        .zip(&b.1)
        .all(|(x, y)| x.to_bits() == y.to_bits()));
    // while the rendered image shows the window
    let (l, _) = render(&r, &looked, pose, 2.0);
    assert!(l.chunks(3).filter(|p| p == &[255, 255, 255]).count() > 1000);
}

#[test]
fn satin_and_glossy_highlights_depend_on_the_camera_position() {
    // a plain side wall with the light ahead: its highlight is where the view ray mirrors
    // the light, so each camera sees it at another place on the wall (a surface pattern
    // would be at the same place)
    let r = default_renderer();
    let wall = "[[world.walls]]\nfrom = [-1, -1.05]\nto = [20, -1.05]\nheight_m = 3\n";
    let light = "[look.light]\ndirection = [1, 0.4, 0.1]\n";
    let matte = scenario(&format!(
        "{light}[look.surfaces]\nwalls = {{ contrast = 0.0 }}\n{wall}"
    ));
    let pose = ChairPose::default();
    let (ml, mr) = render(&r, &matte, pose, 0.0);
    for material in ["satin", "glossy"] {
        let s = scenario(&format!(
            "{light}[look.surfaces]\nwalls = {{ contrast = 0.0, material = \"{material}\" }}\n{wall}"
        ));
        let (sl, sr) = render(&r, &s, pose, 0.0);
        let look = s.look();
        // the highlight's centroid along the wall (world x), per camera
        let mut centroid = [0.0; 2];
        for (camera, (shiny, plain)) in [(&sl, &ml), (&sr, &mr)].into_iter().enumerate() {
            let view = r.view(&s, &look, pose, 0.0, camera);
            let (mut sum_w, mut sum_wx, mut peak) = (0.0, 0.0, 0.0f64);
            for v in 0..480 {
                let [bx, bz] = r.row_xz[v];
                let mut cand = [0u16; MAX_OBSTACLES];
                let n_cand = view.row_candidates(v as i32, &mut cand);
                for u in 0..640 {
                    let add = f64::from(px(shiny, u, v)[0]) - f64::from(px(plain, u, v)[0]);
                    assert!(add >= 0.0, "{material}: a highlight only adds");
                    let d = view.ray(bx, r.col_y[u], bz);
                    let (t, surface) = view.trace(&cand[..n_cand], u as i32, d);
                    if matches!(surface, Surface::Box(_)) {
                        sum_w += add;
                        sum_wx += add * (view.origin[0] + t * d[0]);
                        peak = peak.max(add);
                    } else {
                        assert_eq!(add, 0.0, "{material}: the matte floor has no highlight");
                    }
                }
            }
            assert!(peak >= 5.0, "{material}: no highlight ({peak})");
            centroid[camera] = sum_wx / sum_w;
        }
        // the right camera is 0.12 m nearer the wall: its mirror point is nearer too
        assert!(
            centroid[0] - centroid[1] > 0.05,
            "{material}: highlight at x {:.3} m (left) and {:.3} m (right)",
            centroid[0],
            centroid[1]
        );
    }
}
