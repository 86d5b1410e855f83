//! Pictures from hand-made points and maps: colours at known places, clipping, bad
//! arguments, the contact sheet's layout.

use super::*;
use nalgebra::Point3;

fn point(x: f32, y: f32, z: f32, class: PointClass) -> ClassifiedPoint {
    ClassifiedPoint {
        point_in_base: Point3::new(x, y, z),
        height_m: z,
        depth_m: x,
        sigma_z_m: 0.01,
        class,
    }
}

fn colour_at(img: &RgbImage, axes: &PlotAxes, h_m: f32, v_m: f32) -> Rgb<u8> {
    let (x, y) = axes
        .pixel_of(h_m, v_m)
        .unwrap_or_else(|| panic!("({h_m}, {v_m}) is outside the plot"));
    *img.get_pixel(x, y)
}

#[test]
fn axes_map_metres_to_pixels_with_left_on_the_left() {
    let style = PictureStyle::default();
    let view = FrontView::default();
    let a = front_view_axes(&view, &style).unwrap();
    let (x0, y0, w, h) = a.plot_px();
    assert_eq!((w, h), (500, 300), "5 m x 3 m at 100 px/m");
    let (iw, ih) = a.image_size_px();
    assert!(iw > x0 + w && ih > y0 + h);
    // y = +2.5 (left) is the left column, z = 2.5 the top row
    assert_eq!(a.pixel_of(2.4999, 2.4999), Some((x0, y0)));
    assert_eq!(a.pixel_of(-2.4999, -0.4999), Some((x0 + w - 1, y0 + h - 1)));
    assert_eq!(a.pixel_of(0.0, 0.0), Some((x0 + 250, y0 + 250)));
    assert_eq!(a.pixel_of(2.6, 0.0), None);
    assert_eq!(a.pixel_of(f32::NAN, 0.0), None);
    assert_eq!(a.pixel_of(0.0, f32::INFINITY), None);
    // the side view grows to the right
    let s = side_view_axes(&SideView::default(), &style).unwrap();
    let (sx0, _, sw, _) = s.plot_px();
    assert_eq!(sw, 950);
    assert_eq!(s.pixel_of(-0.9999, 0.0).map(|p| p.0), Some(sx0));
}

#[test]
fn front_view_colours_points_by_class_and_nearer_hides_farther() {
    let points = [
        point(3.0, 1.0, 0.5, PointClass::Obstacle),
        point(2.0, -1.0, 2.0, PointClass::Overhead),
        point(4.0, 0.0, -0.2, PointClass::DropOff),
        // the same place twice: the nearer (floor) wins, in either order
        point(5.0, -2.0, 0.8, PointClass::Obstacle),
        point(1.0, -2.0, 0.8, PointClass::Floor),
        point(1.0, 2.0, 0.8, PointClass::Floor),
        point(5.0, 2.0, 0.8, PointClass::Obstacle),
        // outside the depth slab: not drawn
        point(11.0, 0.0, 1.0, PointClass::Obstacle),
    ];
    let style = PictureStyle::default();
    let view = FrontView::default();
    let chair = ChairFootprint::default();
    let img = front_view(&points, &[], &chair, &view, &style).unwrap();
    let a = front_view_axes(&view, &style).unwrap();
    assert_eq!(img.dimensions(), a.image_size_px());
    assert_eq!(colour_at(&img, &a, 1.0, 0.5), palette::OBSTACLE);
    assert_eq!(colour_at(&img, &a, -1.0, 2.0), palette::OVERHEAD);
    assert_eq!(colour_at(&img, &a, 0.0, -0.2), palette::DROP_OFF);
    assert_eq!(colour_at(&img, &a, -2.0, 0.8), palette::FLOOR);
    assert_eq!(colour_at(&img, &a, 2.0, 0.8), palette::FLOOR);
    assert_ne!(colour_at(&img, &a, 0.0, 1.0), palette::OBSTACLE);
    // the h line crosses the plot (dashed, 2 px) and is labelled; the grid is there
    let (_, y) = a.pixel_of(-1.7, chair.height_m).unwrap();
    let (x0, _, w, _) = a.plot_px();
    let on = (x0..x0 + w)
        .filter(|&x| *img.get_pixel(x, y) == palette::CHAIR_HEIGHT)
        .count();
    assert!(on > w as usize / 3 && on < w as usize, "{on} of {w}");
    assert_eq!(colour_at(&img, &a, 1.5, 0.25), palette::GRID_LINE);
    assert_eq!(colour_at(&img, &a, 1.25, 0.25), palette::BACKGROUND);
}

#[test]
fn front_view_draws_a_freespace_between_its_edges() {
    let f = Freespace {
        width_m: 1.0,
        height_m: 1.6,
        centre_x_m: 2.5,
        centre_y_m: 0.5,
        heading_rad: 0.0,
        distance_m: 2.5,
        width_sigma_m: 0.01,
        height_sigma_m: 0.01,
    };
    let style = PictureStyle::default();
    let view = FrontView::default();
    let img = front_view(&[], &[f], &ChairFootprint::default(), &view, &style).unwrap();
    let a = front_view_axes(&view, &style).unwrap();
    // the mouth at the floor from y = 0 to 1, the edges up to the height
    assert_eq!(colour_at(&img, &a, 0.5, 0.0), palette::FREESPACE);
    assert_eq!(colour_at(&img, &a, 0.9, 0.0), palette::FREESPACE);
    assert_eq!(colour_at(&img, &a, 0.995, 1.0), palette::FREESPACE);
    assert_ne!(colour_at(&img, &a, 1.2, 0.0), palette::FREESPACE);
    assert_ne!(colour_at(&img, &a, 0.5, 1.0), palette::FREESPACE);
}

#[test]
fn side_view_keeps_the_slab_and_nearer_y_wins() {
    let points = [
        point(2.5, 0.0, 1.6, PointClass::Overhead),
        point(3.0, 0.3, 0.5, PointClass::Obstacle),
        point(3.0, -0.3, 0.5, PointClass::Floor),
        // beside the corridor: not drawn
        point(4.0, 1.05, 0.5, PointClass::Obstacle),
    ];
    let style = PictureStyle::default();
    let view = SideView::default();
    let chair = ChairFootprint::default();
    let img = side_view(&points, &chair, &view, &style).unwrap();
    let a = side_view_axes(&view, &style).unwrap();
    assert_eq!(colour_at(&img, &a, 2.5, 1.6), palette::OVERHEAD);
    assert_eq!(
        colour_at(&img, &a, 3.0, 0.5),
        palette::FLOOR,
        "y = -0.3 is nearer"
    );
    assert_ne!(colour_at(&img, &a, 4.0, 0.5), palette::OBSTACLE);
    // the chair's front edge, dashed, somewhere up its height
    let (x, _) = a.pixel_of(chair.front_m, 0.0).unwrap();
    let (_, y0) = a.pixel_of(0.0, chair.height_m).unwrap();
    let (_, y1) = a.pixel_of(0.0, 0.0).unwrap();
    let hits = (y0..y1)
        .filter(|&y| {
            (x.saturating_sub(1)..=x + 1).any(|xx| *img.get_pixel(xx, y) == palette::CHAIR)
        })
        .count();
    assert!(hits > 50, "{hits}");
}

#[test]
fn points_anywhere_are_clipped_never_a_panic() {
    let mut points = Vec::new();
    for v in [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::MAX,
        -f32::MAX,
        1.0e30,
        -3.0,
        2.499,
        -2.5,
    ] {
        for class in [PointClass::Obstacle, PointClass::Floor] {
            points.push(point(v, 0.5, 0.5, class));
            points.push(point(1.0, v, 0.5, class));
            points.push(point(1.0, 0.5, v, class));
            points.push(point(v, v, v, class));
        }
    }
    let nan_fs = Freespace {
        width_m: f32::NAN,
        height_m: f32::INFINITY,
        centre_x_m: f32::INFINITY,
        centre_y_m: 1.0e30,
        heading_rad: f32::NAN,
        ..Freespace::default()
    };
    let far_fs = Freespace {
        width_m: 1.0e30,
        height_m: -5.0,
        centre_x_m: 1.0e30,
        centre_y_m: -1.0e30,
        heading_rad: 1.0e30,
        ..Freespace::default()
    };
    let style = PictureStyle {
        point_size_px: 5,
        legend: false,
        ..PictureStyle::default()
    };
    let chair = ChairFootprint::default();
    let front = front_view(
        &points,
        &[nan_fs, far_fs],
        &chair,
        &FrontView::default(),
        &style,
    )
    .unwrap();
    let side = side_view(&points, &chair, &SideView::default(), &style).unwrap();
    // nothing spills outside the plots
    for (img, a) in [
        (
            &front,
            front_view_axes(&FrontView::default(), &style).unwrap(),
        ),
        (&side, side_view_axes(&SideView::default(), &style).unwrap()),
    ] {
        let (x0, y0, w, h) = a.plot_px();
        for (x, y, p) in img.enumerate_pixels() {
            if x < x0 || x >= x0 + w || y < y0 || y >= y0 + h {
                assert_ne!(*p, palette::OBSTACLE, "({x}, {y}) outside the plot");
            }
        }
    }
    let mut map = DistanceMap {
        polar_start_rad: f32::NAN,
        polar_bin_rad: 1.0e30,
        freespace_count: 99,
        ..DistanceMap::default()
    };
    map.polar_range_m[3] = f32::NAN;
    map.polar_range_m[4] = -1.0;
    map.polar_range_m[5] = 1.0e30;
    map.grid[0] = 200;
    map.freespaces[0] = nan_fs;
    map.freespaces[1] = far_fs;
    distance_map_view(&map, &chair, &TopView::default(), &style).unwrap();
}

fn test_map() -> DistanceMap {
    let mut map = DistanceMap {
        polar_start_rad: -(POLAR_BINS_F / 2.0) * 0.5f32.to_radians(),
        polar_bin_rad: 0.5f32.to_radians(),
        grid_cell_m: 0.05,
        grid_origin_x_m: 0.0,
        grid_origin_y_m: 2.0,
        ..DistanceMap::default()
    };
    let mut set = |x: f32, y: f32, code: u8| {
        let r = ((x - map.grid_origin_x_m) / map.grid_cell_m).floor() as usize;
        let k = ((map.grid_origin_y_m - y) / map.grid_cell_m).floor() as usize;
        map.grid[r * GRID_COLS + k] = code;
    };
    for i in 0..20 {
        for j in 0..20 {
            let (x, y) = (1.0 + i as f32 * 0.05, 1.0 - j as f32 * 0.05);
            set(x, y, cell::FREE);
        }
    }
    set(4.02, 1.52, cell::OBSTACLE);
    set(4.02, -1.48, cell::OVERHEAD);
    set(5.02, 0.02, cell::DROP_OFF);
    map
}

const POLAR_BINS_F: f32 = ipc_types::POLAR_BINS as f32;

#[test]
fn distance_map_cells_keep_their_colours() {
    let map = test_map();
    let style = PictureStyle::default();
    let view = TopView::default();
    let img = distance_map_view(&map, &ChairFootprint::default(), &view, &style).unwrap();
    let a = distance_map_axes(&view, &style).unwrap();
    assert_eq!(img.dimensions(), a.image_size_px());
    // pixel (y, x) metres
    assert_eq!(colour_at(&img, &a, 0.6, 1.3), palette::FREE);
    assert_eq!(colour_at(&img, &a, 1.52, 4.02), palette::OBSTACLE);
    assert_eq!(colour_at(&img, &a, -1.48, 4.02), palette::OVERHEAD);
    assert_eq!(colour_at(&img, &a, 0.02, 5.02), palette::DROP_OFF);
    assert_eq!(colour_at(&img, &a, -0.2, 3.5), palette::UNKNOWN);
    // outside the grid: paper
    assert_eq!(colour_at(&img, &a, 2.2, 3.5), palette::BACKGROUND);
    // the chair's outline at its front edge, the origin cross
    let chair = ChairFootprint::default();
    assert_eq!(
        colour_at(&img, &a, 0.2, chair.front_m - 0.005),
        palette::CHAIR
    );
    assert_eq!(colour_at(&img, &a, 0.0, 0.0), palette::CHAIR);
    // range rings: 1 m ahead is on the first ring
    assert_eq!(colour_at(&img, &a, -0.3, 0.954), palette::RING);
}

#[test]
fn the_scan_is_drawn_where_its_ranges_are() {
    let mut map = test_map();
    // straight ahead, 3 m: the bins either side of 0 rad
    let mid = ipc_types::POLAR_BINS / 2;
    for b in mid - 4..mid + 4 {
        map.polar_range_m[b] = 3.0;
    }
    let style = PictureStyle::default();
    let view = TopView::default();
    let img = distance_map_view(&map, &ChairFootprint::default(), &view, &style).unwrap();
    let a = distance_map_axes(&view, &style).unwrap();
    assert_eq!(colour_at(&img, &a, 0.0, 3.0), palette::SCAN);
    assert_eq!(colour_at(&img, &a, 0.05, 3.0), palette::SCAN);
    assert_ne!(colour_at(&img, &a, 0.0, 3.2), palette::SCAN);
}

#[test]
fn map_freespaces_get_a_mouth_a_marker_and_a_label() {
    let mut map = test_map();
    map.freespace_count = 2;
    map.freespaces[0] = Freespace {
        width_m: 1.0,
        height_m: f32::MAX,
        centre_x_m: 2.5,
        centre_y_m: 0.0,
        heading_rad: 0.0,
        distance_m: 2.5,
        ..Freespace::default()
    };
    let heading = 0.4f32;
    map.freespaces[1] = Freespace {
        width_m: 0.8,
        height_m: 1.2,
        centre_x_m: 4.0 * heading.cos(),
        centre_y_m: 4.0 * heading.sin(),
        heading_rad: heading,
        distance_m: 4.0,
        ..Freespace::default()
    };
    let style = PictureStyle::default();
    let view = TopView::default();
    let img = distance_map_view(&map, &ChairFootprint::default(), &view, &style).unwrap();
    let a = distance_map_axes(&view, &style).unwrap();
    // the first mouth lies across x = 2.5 from y = -0.5 to 0.5
    assert_eq!(colour_at(&img, &a, 0.45, 2.5), palette::FREESPACE);
    assert_eq!(colour_at(&img, &a, -0.45, 2.5), palette::FREESPACE);
    assert_ne!(colour_at(&img, &a, -0.6, 2.5), palette::FREESPACE);
    // the second is perpendicular to its heading: its ends are 0.4 m off the centre
    let (s, c) = heading.sin_cos();
    let f = map.freespaces[1];
    for sign in [-1.0f32, 1.0] {
        let (x, y) = (
            f.centre_x_m - sign * s * 0.35,
            f.centre_y_m + sign * c * 0.35,
        );
        assert_eq!(colour_at(&img, &a, y, x), palette::FREESPACE, "({x}, {y})");
    }
    assert_eq!(
        colour_at(&img, &a, f.centre_y_m, f.centre_x_m),
        palette::FREESPACE,
        "marker"
    );
    assert_eq!(freespace_label(0, &map.freespaces[0]), "w1=1.00 m h1=open");
    assert_eq!(freespace_label(1, &f), "w2=0.80 m h2=1.20 m");
    for (i, f) in freespaces(&map).iter().enumerate() {
        assert!(
            find_text(&img, &freespace_label(i, f), style.font_scale).is_some(),
            "label {i} not found whole"
        );
    }
}

/// Where `text` (ink on paper, at `scale`) appears whole in `img`: its top left corner.
fn find_text(img: &RgbImage, text: &str, scale: u32) -> Option<(u32, u32)> {
    let (w, h) = font::text_size_px(text, scale);
    let mut t = RgbImage::from_pixel(w, h, palette::BACKGROUND);
    font::draw_text(&mut t, 0, 0, text, scale, palette::INK);
    let ink: Vec<(u32, u32)> = t
        .enumerate_pixels()
        .filter(|(_, _, p)| **p == palette::INK)
        .map(|(x, y, _)| (x, y))
        .collect();
    let paper: Vec<(u32, u32)> = t
        .enumerate_pixels()
        .filter(|(_, _, p)| **p == palette::BACKGROUND)
        .map(|(x, y, _)| (x, y))
        .collect();
    let (iw, ih) = img.dimensions();
    for y in 0..ih.saturating_sub(h) {
        for x in 0..iw.saturating_sub(w) {
            if ink
                .iter()
                .all(|&(dx, dy)| *img.get_pixel(x + dx, y + dy) == palette::INK)
                && paper
                    .iter()
                    .all(|&(dx, dy)| *img.get_pixel(x + dx, y + dy) == palette::BACKGROUND)
            {
                return Some((x, y));
            }
        }
    }
    None
}

#[test]
fn bad_arguments_are_rejected_with_their_values() {
    let chair = ChairFootprint::default();
    let map = DistanceMap::default();
    let err = |style: PictureStyle| front_view(&[], &[], &chair, &FrontView::default(), &style);
    let d = PictureStyle::default();
    assert_eq!(
        err(PictureStyle {
            pixels_per_metre: 0.0,
            ..d
        }),
        Err(PictureError::NotPositive {
            field: "pixels_per_metre",
            value: 0.0
        })
    );
    assert!(matches!(
        err(PictureStyle {
            pixels_per_metre: f32::NAN,
            ..d
        }),
        Err(PictureError::NotPositive {
            field: "pixels_per_metre",
            ..
        })
    ));
    assert_eq!(
        err(PictureStyle { font_scale: 0, ..d }),
        Err(PictureError::OutOfBounds {
            field: "font_scale",
            value: 0,
            min: 1,
            max: MAX_FONT_SCALE
        })
    );
    assert!(matches!(
        err(PictureStyle {
            point_size_px: 0,
            ..d
        }),
        Err(PictureError::OutOfBounds {
            field: "point_size_px",
            ..
        })
    ));
    assert!(matches!(
        err(PictureStyle {
            grid_step_m: 0.01,
            ..d
        }),
        Err(PictureError::StepTooSmall {
            field: "grid_step_m",
            ..
        })
    ));
    assert!(matches!(
        err(PictureStyle {
            pixels_per_metre: 5000.0,
            ..d
        }),
        Err(PictureError::ImageSize {
            what: "front view",
            ..
        })
    ));
    let bad_range = FrontView {
        z_m: AxisRange::new(1.0, 1.0),
        ..FrontView::default()
    };
    assert_eq!(
        front_view(&[], &[], &chair, &bad_range, &d),
        Err(PictureError::Range {
            field: "front.z_m",
            min_m: 1.0,
            max_m: 1.0
        })
    );
    let nan_range = SideView {
        y_m: AxisRange::new(f32::NAN, 1.0),
        ..SideView::default()
    };
    assert!(matches!(
        side_view(&[], &chair, &nan_range, &d),
        Err(PictureError::Range {
            field: "side.y_m",
            ..
        })
    ));
    let no_chair = ChairFootprint {
        width_m: -0.64,
        ..chair
    };
    assert_eq!(
        distance_map_view(&map, &no_chair, &TopView::default(), &d),
        Err(PictureError::NotPositive {
            field: "chair.width_m",
            value: -0.64
        })
    );
    let bad_cells = DistanceMap {
        grid_cell_m: 0.0,
        ..DistanceMap::default()
    };
    assert_eq!(
        distance_map_view(&bad_cells, &chair, &TopView::default(), &d),
        Err(PictureError::Map {
            field: "grid_cell_m",
            value: 0.0
        })
    );
    let rings = TopView {
        ring_step_m: f32::INFINITY,
        ..TopView::default()
    };
    assert!(matches!(
        distance_map_view(&map, &chair, &rings, &d),
        Err(PictureError::NotPositive {
            field: "top.ring_step_m",
            ..
        })
    ));
    // and the messages name the value
    let e = PictureError::NotPositive {
        field: "pixels_per_metre",
        value: -3.0,
    };
    assert_eq!(
        e.to_string(),
        "pixels_per_metre = -3 must be a finite number > 0"
    );
}

#[test]
fn the_contact_sheet_lays_panels_out_in_rows_with_titles() {
    let red = RgbImage::from_pixel(300, 200, Rgb([255, 0, 0]));
    let green = RgbImage::from_pixel(400, 100, Rgb([0, 255, 0]));
    let blue = RgbImage::from_pixel(500, 50, Rgb([0, 0, 255]));
    let style = SheetStyle {
        max_width_px: 800,
        gap_px: 10,
        font_scale: 1,
    };
    let panels = [
        Panel {
            title: "Red",
            image: &red,
        },
        Panel {
            title: "green",
            image: &green,
        },
        Panel {
            title: "blue",
            image: &blue,
        },
    ];
    let sheet = contact_sheet("Sheet", &panels, &style).unwrap();
    // title line (scale 2: 20 px) + gap; panel titles 16 px; rows of 200 and 50
    let head = 10 + 20 + 10;
    let title_h = 16;
    let row2 = head + title_h + 200 + 10;
    assert_eq!(sheet.width(), 10 + 300 + 10 + 400 + 10);
    assert_eq!(sheet.height(), row2 + title_h + 50 + 10);
    assert_eq!(*sheet.get_pixel(10, head + title_h), Rgb([255, 0, 0]));
    assert_eq!(
        *sheet.get_pixel(309, head + title_h + 199),
        Rgb([255, 0, 0])
    );
    assert_eq!(*sheet.get_pixel(320, head + title_h), Rgb([0, 255, 0]));
    assert_eq!(*sheet.get_pixel(10, row2 + title_h), Rgb([0, 0, 255]));
    assert_eq!(*sheet.get_pixel(320, head + title_h + 150), palette::SHEET);
    // titles are ink above their panels
    let ink = |x0: u32, y0: u32, w: u32, h: u32| {
        (y0..y0 + h)
            .flat_map(|y| (x0..x0 + w).map(move |x| (x, y)))
            .filter(|&(x, y)| *sheet.get_pixel(x, y) == palette::INK)
            .count()
    };
    assert!(ink(10, 10, 60, 20) > 20, "sheet title");
    assert!(ink(10, head, 30, 10) > 10, "first panel title");
    assert!(ink(320, head, 30, 10) > 10, "second panel title");
    assert!(ink(10, row2, 30, 10) > 10, "third panel title");
    assert_eq!(ink(10, head + title_h, 300, 200), 0);

    assert_eq!(contact_sheet("", &[], &style), Err(PictureError::NoPanels));
    let empty = RgbImage::new(0, 5);
    assert!(matches!(
        contact_sheet(
            "",
            &[Panel {
                title: "none",
                image: &empty
            }],
            &style
        ),
        Err(PictureError::EmptyPanel { index: 0, .. })
    ));
    let huge = RgbImage::new(8190, 10);
    assert!(matches!(
        contact_sheet(
            "",
            &[Panel {
                title: "wide",
                image: &huge
            }],
            &style
        ),
        Err(PictureError::ImageSize { .. })
    ));
}
