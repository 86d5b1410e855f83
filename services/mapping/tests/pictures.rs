//! The pictures of whole scenes: the capture renderer's ground-truth disparity, encoded to
//! u16 Q4 as on the wire, through `Mapper`, then drawn. Checks what a person would look
//! for: the obstacle where the box is, the bar's colour at its height, the labels whole.

// A test that cannot set up its scene should stop loudly.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use capture::render::{CameraModel, CameraMount, ChairPose, Renderer};
use capture::scenario::load_scenario;
use ipc_types::{cell, DistanceMap, GRID_COLS, GRID_ROWS};
use mapping::pictures::{
    self, font, palette, ChairFootprint, FrontView, Panel, PictureStyle, Rgb, RgbImage, SheetStyle,
    SideView, TopView,
};
use mapping::{DisparityView, Mapper, MappingConfig};

/// One mapped frame of a scene, with its left image.
struct Frame {
    mapper: Mapper,
    map: Box<DistanceMap>,
    left: RgbImage,
    disparity_px: Vec<f32>,
}

fn frame(name: &str) -> Frame {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/scenes")
        .join(format!("{name}.toml"));
    let scenario = load_scenario(&path).unwrap();
    let renderer = Renderer::new(CameraModel::default(), CameraMount::default()).unwrap();
    let c = *renderer.camera();
    let pose = ChairPose {
        x_m: scenario.start.x_m,
        y_m: scenario.start.y_m,
        yaw_rad: scenario.start.yaw_rad,
    };
    let n = c.pixel_count();
    let (mut disp, mut depth) = (vec![0.0f32; n], vec![0.0f32; n]);
    renderer
        .ground_truth_into(&scenario, pose, 0.0, &mut disp, &mut depth)
        .unwrap();
    let (mut left, mut right) = (vec![0u8; c.rgb_len()], vec![0u8; c.rgb_len()]);
    renderer
        .render_into(&scenario, pose, 0.0, &mut left, &mut right)
        .unwrap();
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
    let mut mapper = Mapper::new(MappingConfig::default(), c.width_px, c.height_px).unwrap();
    let mut map = Box::new(DistanceMap::default());
    mapper
        .process_into(
            DisparityView::q4(&q4, c.width_px, c.height_px, geometry),
            &mut map,
        )
        .unwrap();
    Frame {
        mapper,
        map,
        left: RgbImage::from_raw(c.width_px, c.height_px, left).unwrap(),
        disparity_px: disp,
    }
}

fn chair(f: &Frame) -> ChairFootprint {
    ChairFootprint::from_config(f.mapper.config())
}

fn cell_at(map: &DistanceMap, x_m: f32, y_m: f32) -> u8 {
    let row = ((x_m - map.grid_origin_x_m) / map.grid_cell_m).floor() as usize;
    let col = ((map.grid_origin_y_m - y_m) / map.grid_cell_m).floor() as usize;
    map.grid[row * GRID_COLS + col]
}

/// Pixels of colour `c` in the picture of the square `half_m` round (h, v) metres.
fn count_near(
    img: &RgbImage,
    axes: &pictures::PlotAxes,
    h_m: f32,
    v_m: f32,
    half_m: f32,
    c: Rgb<u8>,
) -> (usize, usize) {
    let (x0, y0) = axes.pixel_of(h_m + half_m, v_m + half_m).unwrap();
    let (x1, y1) = axes.pixel_of(h_m - half_m, v_m - half_m).unwrap();
    let (xa, xb) = (x0.min(x1), x0.max(x1));
    let (ya, yb) = (y0.min(y1), y0.max(y1));
    let mut hits = 0;
    let mut all = 0;
    for y in ya..yb {
        for x in xa..xb {
            all += 1;
            if *img.get_pixel(x, y) == c {
                hits += 1;
            }
        }
    }
    (hits, all)
}

/// Pixels of colour `c` along the row at `v_m`, between `h0_m` and `h1_m`.
fn count_along(
    img: &RgbImage,
    axes: &pictures::PlotAxes,
    v_m: f32,
    h0_m: f32,
    h1_m: f32,
    c: Rgb<u8>,
) -> (usize, usize) {
    let (xa, y) = axes.pixel_of(h0_m, v_m).unwrap();
    let (xb, _) = axes.pixel_of(h1_m, v_m).unwrap();
    let (xa, xb) = (xa.min(xb), xa.max(xb));
    let hits = (xa..xb).filter(|&x| *img.get_pixel(x, y) == c).count();
    (hits, (xb - xa) as usize)
}

/// Where `text` (colour `ink` on white paper) appears whole in `img`.
fn find_text(img: &RgbImage, text: &str, scale: u32, ink: Rgb<u8>) -> Option<(u32, u32)> {
    find_text_on(img, text, scale, ink, palette::BACKGROUND)
}

/// Where `text` (colour `ink` on `paper`) appears whole in `img`.
fn find_text_on(
    img: &RgbImage,
    text: &str,
    scale: u32,
    ink: Rgb<u8>,
    paper: Rgb<u8>,
) -> Option<(u32, u32)> {
    let (w, h) = font::text_size_px(text, scale);
    let mut t = RgbImage::from_pixel(w, h, paper);
    font::draw_text(&mut t, 0, 0, text, scale, ink);
    let pattern: Vec<(u32, u32, Rgb<u8>)> =
        t.enumerate_pixels().map(|(x, y, p)| (x, y, *p)).collect();
    let first_ink = pattern.iter().position(|p| p.2 == ink)?;
    let (fx, fy, _) = pattern[first_ink];
    let (iw, ih) = img.dimensions();
    for y in 0..ih.saturating_sub(h) {
        for x in 0..iw.saturating_sub(w) {
            if *img.get_pixel(x + fx, y + fy) == ink
                && pattern
                    .iter()
                    .all(|&(dx, dy, c)| *img.get_pixel(x + dx, y + dy) == c)
            {
                return Some((x, y));
            }
        }
    }
    None
}

#[test]
fn the_distance_map_shows_the_boxes_the_floor_and_both_freespaces() {
    let f = frame("two-gaps-110-070");
    let style = PictureStyle::default();
    let view = TopView::default();
    let img = pictures::distance_map_view(&f.map, &chair(&f), &view, &style).unwrap();
    let axes = pictures::distance_map_axes(&view, &style).unwrap();
    assert_eq!(img.dimensions(), axes.image_size_px());

    // the middle box's front (y -0.25 .. 0.15, 2.5 m ahead) is an obstacle cell, and
    // most of that cell's pixels are the obstacle colour (the scan runs along its front)
    assert_eq!(cell_at(&f.map, 2.52, -0.05), cell::OBSTACLE);
    let (hits, all) = count_near(&img, &axes, -0.075, 2.525, 0.025, palette::OBSTACLE);
    assert!(hits * 3 > all, "{hits} of {all} obstacle-coloured");
    // the floor beyond the left gap is free
    assert_eq!(cell_at(&f.map, 4.52, 0.57), cell::FREE);
    let (hits, all) = count_near(&img, &axes, 0.575, 4.525, 0.02, palette::FREE);
    assert_eq!(hits, all);

    // cell by cell: at each cell's centre the cell's colour, unless a mark is drawn there
    let marks = [
        palette::SCAN,
        palette::RING,
        palette::CHAIR,
        palette::FREESPACE,
        palette::BACKGROUND,
        palette::INK,
        palette::FLOOR_LINE,
        palette::UNKNOWN_EDGE,
    ];
    let mut shown = [0usize; 6];
    let mut cells = [0usize; 6];
    for r in 0..GRID_ROWS {
        for k in 0..GRID_COLS {
            let code = f.map.grid[r * GRID_COLS + k];
            let x_m = f.map.grid_origin_x_m + (r as f32 + 0.5) * f.map.grid_cell_m;
            let y_m = f.map.grid_origin_y_m - (k as f32 + 0.5) * f.map.grid_cell_m;
            let (px, py) = axes.pixel_of(y_m, x_m).unwrap();
            let p = *img.get_pixel(px, py);
            cells[code as usize] += 1;
            if p == pictures::cell_colour(code) {
                shown[code as usize] += 1;
            } else {
                assert!(
                    marks.contains(&p),
                    "cell ({r}, {k}) code {code} shows {p:?}"
                );
            }
        }
    }
    for code in [cell::OUT_OF_VIEW, cell::FREE, cell::OBSTACLE] {
        let (s, n) = (shown[code as usize], cells[code as usize]);
        assert!(n > 0 && s * 10 >= n * 7, "code {code}: {s} of {n} shown");
    }

    // both freespaces are labelled, whole and readable, in the map's order
    let fs = pictures::freespaces(&f.map);
    assert_eq!(fs.len(), 2, "{fs:?}");
    for (i, fsp) in fs.iter().enumerate() {
        let text = pictures::freespace_label(i, fsp);
        assert!(
            text.ends_with("h1=open") || text.ends_with("h2=open"),
            "{text}"
        );
        let at = find_text(&img, &text, style.font_scale, palette::INK);
        assert!(at.is_some(), "label {text:?} not found whole");
        // and its mouth is drawn at its centre
        let (hits, _) = count_near(
            &img,
            &axes,
            fsp.centre_y_m,
            fsp.centre_x_m,
            0.03,
            palette::FREESPACE,
        );
        assert!(hits > 10, "freespace {i}: {hits}");
    }
    assert_eq!(
        pictures::freespace_label(0, &fs[0]).split(' ').next(),
        Some("w1=0.70"),
        "nearest first, then by the map's order: {fs:?}"
    );
}

#[test]
fn the_front_view_shows_a_bar_at_its_height_in_its_class_colour() {
    let style = PictureStyle::default();
    let view = FrontView::default();
    let axes = pictures::front_view_axes(&view, &style).unwrap();
    // 1.6 m: above the chair (1.35 m), overhead
    let f = frame("bar-160");
    let img = pictures::front_view(
        f.mapper.points(),
        pictures::freespaces(&f.map),
        &chair(&f),
        &view,
        &style,
    )
    .unwrap();
    let (hits, all) = count_along(&img, &axes, 1.625, 0.4, -0.4, palette::OVERHEAD);
    assert!(
        hits * 10 >= all * 9,
        "bar at 1.6 m: {hits} of {all} overhead"
    );
    let (hits, _) = count_along(&img, &axes, 1.625, 0.4, -0.4, palette::OBSTACLE);
    assert_eq!(hits, 0);
    // the pillars (y 0.5 .. 1.0) are obstacles at 1 m, the gap between them is open
    let (hits, all) = count_along(&img, &axes, 1.0, 0.95, 0.55, palette::OBSTACLE);
    assert!(hits * 10 >= all * 9, "pillar: {hits} of {all}");
    let (hits, _) = count_along(&img, &axes, 1.0, 0.3, -0.3, palette::OBSTACLE);
    assert_eq!(hits, 0, "nothing stands in the gap");
    // the h line is labelled, the freespace too
    assert!(find_text(&img, "h=1.35 m", style.font_scale, palette::CHAIR_HEIGHT).is_some());
    assert!(find_text(&img, "w1=1.00 m h1=1.60 m", style.font_scale, palette::INK).is_some());

    // 1.2 m: under the chair's height, an obstacle
    let f = frame("bar-120");
    let img = pictures::front_view(
        f.mapper.points(),
        pictures::freespaces(&f.map),
        &chair(&f),
        &view,
        &style,
    )
    .unwrap();
    let (hits, all) = count_along(&img, &axes, 1.225, 0.4, -0.4, palette::OBSTACLE);
    assert!(
        hits * 10 >= all * 9,
        "bar at 1.2 m: {hits} of {all} obstacle"
    );
    let (hits, _) = count_along(&img, &axes, 1.225, 0.4, -0.4, palette::OVERHEAD);
    assert_eq!(hits, 0);
    assert!(find_text(&img, "w1=1.00 m h1=1.20 m", style.font_scale, palette::INK).is_some());
}

#[test]
fn the_side_view_shows_the_bar_over_the_corridor_and_the_floor_under_it() {
    let f = frame("bar-160");
    let style = PictureStyle::default();
    let c = chair(&f);
    let view = SideView::for_chair(&c);
    let img = pictures::side_view(f.mapper.points(), &c, &view, &style).unwrap();
    let axes = pictures::side_view_axes(&view, &style).unwrap();
    // the bar's face at x = 2.475, z 1.6 .. 1.65
    let (hits, _) = count_near(&img, &axes, 2.48, 1.625, 0.02, palette::OVERHEAD);
    assert!(hits >= 4, "bar: {hits}");
    // floor points along z = 0 from 2 to 6 m, in more than half the columns (the floor
    // line itself is drawn over them; far away the image rows thin out)
    let (xa, _) = axes.pixel_of(2.0, 0.0).unwrap();
    let (xb, _) = axes.pixel_of(6.0, 0.0).unwrap();
    let (_, ya) = axes.pixel_of(2.0, 0.02).unwrap();
    let (_, yb) = axes.pixel_of(2.0, -0.02).unwrap();
    let columns = (xa..xb)
        .filter(|&x| (ya..=yb).any(|y| *img.get_pixel(x, y) == palette::FLOOR))
        .count();
    assert!(
        columns * 2 > (xb - xa) as usize,
        "floor: {columns} of {}",
        xb - xa
    );
    // the pillars are beside the corridor: nothing stands at 1 m
    let (hits, _) = count_along(&img, &axes, 1.0, 2.0, 3.0, palette::OBSTACLE);
    assert_eq!(hits, 0);
    assert!(find_text(&img, "h=1.35 m", style.font_scale, palette::CHAIR_HEIGHT).is_some());
}

#[test]
fn a_step_down_is_drawn_as_drop_off() {
    let f = frame("step-down-010");
    let style = PictureStyle::default();
    let view = TopView::default();
    let img = pictures::distance_map_view(&f.map, &chair(&f), &view, &style).unwrap();
    let axes = pictures::distance_map_axes(&view, &style).unwrap();
    assert_eq!(cell_at(&f.map, 3.22, 0.02), cell::DROP_OFF);
    let (hits, all) = count_near(&img, &axes, 0.025, 3.225, 0.025, palette::DROP_OFF);
    assert_eq!(hits, all);
    let front = pictures::front_view(
        f.mapper.points(),
        &[],
        &chair(&f),
        &FrontView::default(),
        &style,
    )
    .unwrap();
    let faxes = pictures::front_view_axes(&FrontView::default(), &style).unwrap();
    // the lower floor, 10 cm down, in the drop-off colour
    let (hits, all) = count_along(&front, &faxes, -0.1, 0.5, -0.5, palette::DROP_OFF);
    assert!(hits * 2 > all, "{hits} of {all}");
}

#[test]
fn the_contact_sheet_holds_every_picture() {
    let f = frame("table-low");
    let style = PictureStyle::default();
    let c = chair(&f);
    let fs = pictures::freespaces(&f.map);
    let front =
        pictures::front_view(f.mapper.points(), fs, &c, &FrontView::default(), &style).unwrap();
    let side =
        pictures::side_view(f.mapper.points(), &c, &SideView::for_chair(&c), &style).unwrap();
    let top = pictures::distance_map_view(&f.map, &c, &TopView::default(), &style).unwrap();
    let (w, h) = f.left.dimensions();
    let disp = RgbImage::from_fn(w, h, |u, v| {
        let d = f.disparity_px[(v * w + u) as usize];
        let g = if d.is_finite() {
            (d * 4.0).clamp(0.0, 255.0) as u8
        } else {
            0
        };
        Rgb([g, g, g])
    });
    let panels = [
        Panel {
            title: "left image",
            image: &f.left,
        },
        Panel {
            title: "disparity",
            image: &disp,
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
    ];
    let sheet = pictures::contact_sheet("table-low", &panels, &SheetStyle::default()).unwrap();
    assert!(sheet.width() <= SheetStyle::default().max_width_px.max(top.width() + 32));
    // every panel's pixels are on the sheet: as many of each class colour as in the panels
    let count = |img: &RgbImage, c: Rgb<u8>| img.pixels().filter(|p| **p == c).count();
    for c in [
        palette::OBSTACLE,
        palette::OVERHEAD,
        palette::FREE,
        palette::FLOOR,
        palette::CHAIR_HEIGHT,
    ] {
        let want: usize = panels.iter().map(|p| count(p.image, c)).sum();
        assert!(want > 0, "{c:?}");
        assert!(count(&sheet, c) >= want, "{c:?}");
    }
    for p in &panels {
        assert!(
            find_text_on(&sheet, p.title, 2, palette::INK, palette::SHEET).is_some(),
            "title {:?}",
            p.title
        );
    }
}
