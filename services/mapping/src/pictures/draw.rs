//! Clipped raster primitives on an [`RgbImage`]: every write is bounded by a clip rectangle
//! inside the image, and coordinates that are NaN, infinite or far outside draw nothing.

use image::{Rgb, RgbImage};

/// A half-open pixel rectangle `[x0, x1) x [y0, y1)`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Rect {
    pub x0: i64,
    pub y0: i64,
    pub x1: i64,
    pub y1: i64,
}

impl Rect {
    pub fn new(x0: i64, y0: i64, width: i64, height: i64) -> Self {
        Self {
            x0,
            y0,
            x1: x0.saturating_add(width),
            y1: y0.saturating_add(height),
        }
    }

    /// The whole of `img`.
    pub fn of(img: &RgbImage) -> Self {
        Self::new(0, 0, i64::from(img.width()), i64::from(img.height()))
    }

    pub fn width(&self) -> i64 {
        self.x1 - self.x0
    }

    pub fn height(&self) -> i64 {
        self.y1 - self.y0
    }

    pub fn intersect(&self, o: &Self) -> Self {
        Self {
            x0: self.x0.max(o.x0),
            y0: self.y0.max(o.y0),
            x1: self.x1.min(o.x1),
            y1: self.y1.min(o.y1),
        }
    }

    pub fn overlaps(&self, o: &Self) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }

    pub fn contains_rect(&self, o: &Self) -> bool {
        o.x0 >= self.x0 && o.x1 <= self.x1 && o.y0 >= self.y0 && o.y1 <= self.y1
    }

    pub fn grow(&self, by: i64) -> Self {
        Self {
            x0: self.x0 - by,
            y0: self.y0 - by,
            x1: self.x1 + by,
            y1: self.y1 + by,
        }
    }
}

/// Fills `r` (clipped to `clip` and the image).
pub(crate) fn fill_rect(img: &mut RgbImage, clip: Rect, r: Rect, c: Rgb<u8>) {
    let r = r.intersect(&clip).intersect(&Rect::of(img));
    for y in r.y0..r.y1 {
        for x in r.x0..r.x1 {
            // within the image by the intersection
            img.put_pixel(x as u32, y as u32, c);
        }
    }
}

/// A one-pixel outline of `r`, `thickness` pixels inward.
pub(crate) fn outline_rect(img: &mut RgbImage, clip: Rect, r: Rect, thickness: i64, c: Rgb<u8>) {
    let t = thickness.max(1);
    fill_rect(img, clip, Rect { y1: r.y0 + t, ..r }, c);
    fill_rect(img, clip, Rect { y0: r.y1 - t, ..r }, c);
    fill_rect(img, clip, Rect { x1: r.x0 + t, ..r }, c);
    fill_rect(img, clip, Rect { x0: r.x1 - t, ..r }, c);
}

/// Pen for lines: width in pixels and an optional dash pattern (on, off) in pixels.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Pen {
    pub colour: Rgb<u8>,
    pub width_px: u32,
    pub dash_px: Option<(u32, u32)>,
}

impl Pen {
    pub const fn solid(colour: Rgb<u8>, width_px: u32) -> Self {
        Self {
            colour,
            width_px,
            dash_px: None,
        }
    }

    pub const fn dashed(colour: Rgb<u8>, width_px: u32, on_px: u32, off_px: u32) -> Self {
        Self {
            colour,
            width_px,
            dash_px: Some((on_px, off_px)),
        }
    }
}

/// The part of the segment a-b inside `[lo, hi]` on both axes (Liang-Barsky), or `None`.
/// A clipped end is put exactly on the boundary that cut it, so that a segment with far
/// away ends (where `t` loses its precision) keeps its visible part.
fn clip_segment(a: (f64, f64), b: (f64, f64), lo: (f64, f64), hi: (f64, f64)) -> Option<[f64; 4]> {
    let usable = a.0.is_finite()
        && a.1.is_finite()
        && b.0.is_finite()
        && b.1.is_finite()
        && lo.0 <= hi.0
        && lo.1 <= hi.1;
    if !usable {
        return None;
    }
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    // (t, boundary): boundary 0/1 are x = lo/hi, 2/3 are y = lo/hi, 4 none
    let (mut t0, mut k0) = (0.0f64, 4usize);
    let (mut t1, mut k1) = (1.0f64, 4usize);
    for (k, (p, q)) in [
        (-dx, a.0 - lo.0),
        (dx, hi.0 - a.0),
        (-dy, a.1 - lo.1),
        (dy, hi.1 - a.1),
    ]
    .into_iter()
    .enumerate()
    {
        if p == 0.0 {
            if q < 0.0 {
                return None;
            }
            continue;
        }
        let t = q / p;
        if p < 0.0 {
            if t > t0 {
                (t0, k0) = (t, k);
            }
        } else if t < t1 {
            (t1, k1) = (t, k);
        }
        if t0 > t1 {
            return None;
        }
    }
    let end = |t: f64, k: usize| {
        let mut p = (a.0 + t * dx, a.1 + t * dy);
        match k {
            0 => p.0 = lo.0,
            1 => p.0 = hi.0,
            2 => p.1 = lo.1,
            3 => p.1 = hi.1,
            _ => {}
        }
        (p.0.clamp(lo.0, hi.0), p.1.clamp(lo.1, hi.1))
    };
    let (p0, p1) = (end(t0, k0), end(t1, k1));
    Some([p0.0, p0.1, p1.0, p1.1])
}

/// A square brush of `width` pixels centred on pixel (x, y).
fn dab(img: &mut RgbImage, clip: Rect, x: i64, y: i64, width: u32, c: Rgb<u8>) {
    let w = i64::from(width.max(1));
    let x0 = x - (w - 1) / 2;
    let y0 = y - (w - 1) / 2;
    fill_rect(img, clip, Rect::new(x0, y0, w, w), c);
}

/// The segment from `a` to `b` (pixel coordinates, the pixel (i, j) covers
/// `[i, i+1) x [j, j+1)`), clipped to `clip`. Dashes are counted from `a` onward, after
/// the clip.
pub(crate) fn line(img: &mut RgbImage, clip: Rect, a: (f32, f32), b: (f32, f32), pen: Pen) {
    let margin = f64::from(pen.width_px) + 1.0;
    let lo = (clip.x0 as f64 - margin, clip.y0 as f64 - margin);
    let hi = (clip.x1 as f64 + margin, clip.y1 as f64 + margin);
    let Some([x0, y0, x1, y1]) = clip_segment(
        (f64::from(a.0), f64::from(a.1)),
        (f64::from(b.0), f64::from(b.1)),
        lo,
        hi,
    ) else {
        return;
    };
    let steps = (x1 - x0).abs().max((y1 - y0).abs()).ceil().max(1.0);
    let n = steps as i64;
    for i in 0..=n {
        if let Some((on, off)) = pen.dash_px {
            let period = i64::from(on.max(1)) + i64::from(off);
            if i % period >= i64::from(on.max(1)) {
                continue;
            }
        }
        let t = i as f64 / steps;
        let x = (x0 + (x1 - x0) * t).floor() as i64;
        let y = (y0 + (y1 - y0) * t).floor() as i64;
        dab(img, clip, x, y, pen.width_px, pen.colour);
    }
}

/// A circle of radius `r_px` round `centre` as a polyline, clipped to `clip`.
pub(crate) fn circle(img: &mut RgbImage, clip: Rect, centre: (f32, f32), r_px: f32, pen: Pen) {
    if !(r_px.is_finite() && r_px > 0.0 && centre.0.is_finite() && centre.1.is_finite()) {
        return;
    }
    // segments about 2 px long, at least 24, at most what a large image needs
    let n = ((std::f32::consts::TAU * r_px / 2.0).ceil() as u32).clamp(24, 20_000);
    let point = |k: u32| {
        let a = std::f32::consts::TAU * k as f32 / n as f32;
        (centre.0 + r_px * a.cos(), centre.1 + r_px * a.sin())
    };
    let mut prev = point(0);
    for k in 1..=n {
        let p = point(k);
        line(img, clip, prev, p, pen);
        prev = p;
    }
}

/// A filled disc of radius `r_px` round `centre`, clipped to `clip`.
pub(crate) fn disc(img: &mut RgbImage, clip: Rect, centre: (f32, f32), r_px: f32, c: Rgb<u8>) {
    if !(r_px.is_finite() && r_px > 0.0 && centre.0.is_finite() && centre.1.is_finite()) {
        return;
    }
    let r = Rect {
        x0: (centre.0 - r_px).floor().max(-1.0e9) as i64,
        y0: (centre.1 - r_px).floor().max(-1.0e9) as i64,
        x1: (centre.0 + r_px).ceil().min(1.0e9) as i64 + 1,
        y1: (centre.1 + r_px).ceil().min(1.0e9) as i64 + 1,
    }
    .intersect(&clip)
    .intersect(&Rect::of(img));
    for y in r.y0..r.y1 {
        for x in r.x0..r.x1 {
            let (dx, dy) = (x as f32 + 0.5 - centre.0, y as f32 + 0.5 - centre.1);
            if dx * dx + dy * dy <= r_px * r_px {
                img.put_pixel(x as u32, y as u32, c);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: Rgb<u8> = Rgb([255, 255, 255]);
    const K: Rgb<u8> = Rgb([0, 0, 0]);

    fn inked(img: &RgbImage) -> usize {
        img.pixels().filter(|p| **p == K).count()
    }

    #[test]
    fn lines_are_clipped_to_the_rectangle() {
        let mut img = RgbImage::from_pixel(20, 20, W);
        let clip = Rect::new(5, 5, 10, 10);
        line(
            &mut img,
            clip,
            (-100.0, 10.5),
            (100.0, 10.5),
            Pen::solid(K, 1),
        );
        assert_eq!(inked(&img), 10);
        assert_eq!(*img.get_pixel(5, 10), K);
        assert_eq!(*img.get_pixel(14, 10), K);
        assert_eq!(*img.get_pixel(4, 10), W);
        assert_eq!(*img.get_pixel(15, 10), W);
    }

    #[test]
    fn dashes_leave_gaps() {
        let mut img = RgbImage::from_pixel(20, 3, W);
        let clip = Rect::of(&img);
        line(
            &mut img,
            clip,
            (0.5, 1.5),
            (19.5, 1.5),
            Pen::dashed(K, 1, 3, 2),
        );
        let row: Vec<bool> = (0..20).map(|x| *img.get_pixel(x, 1) == K).collect();
        assert_eq!(&row[..6], &[true, true, true, false, false, true]);
    }

    #[test]
    fn non_finite_and_huge_coordinates_draw_nothing_and_never_panic() {
        let mut img = RgbImage::from_pixel(10, 10, W);
        let clip = Rect::of(&img);
        let pen = Pen::solid(K, 3);
        for (a, b) in [
            ((f32::NAN, 0.0), (5.0, 5.0)),
            ((f32::INFINITY, 0.0), (5.0, 5.0)),
            ((0.0, f32::NEG_INFINITY), (5.0, 5.0)),
            ((1.0e30, 1.0e30), (2.0e30, -1.0e30)),
        ] {
            line(&mut img, clip, a, b, pen);
        }
        circle(&mut img, clip, (f32::NAN, 1.0), 3.0, pen);
        circle(&mut img, clip, (1.0e30, 1.0), 1.0e30, pen);
        disc(&mut img, clip, (1.0, 1.0), f32::INFINITY, K);
        disc(&mut img, clip, (-1.0e30, 1.0e30), 4.0, K);
        assert_eq!(inked(&img), 0);
        // a huge segment that crosses the image still draws its visible part
        line(
            &mut img,
            clip,
            (-1.0e30, 5.5),
            (1.0e30, 5.5),
            Pen::solid(K, 1),
        );
        assert_eq!(inked(&img), 10);
    }

    #[test]
    fn a_disc_is_round_and_a_circle_is_hollow() {
        let mut img = RgbImage::from_pixel(21, 21, W);
        let clip = Rect::of(&img);
        disc(&mut img, clip, (10.5, 10.5), 5.0, K);
        assert_eq!(*img.get_pixel(10, 10), K);
        assert_eq!(*img.get_pixel(10, 6), K);
        assert_eq!(*img.get_pixel(6, 6), W, "the corner of the box is outside");
        let mut img = RgbImage::from_pixel(21, 21, W);
        circle(&mut img, clip, (10.5, 10.5), 8.0, Pen::solid(K, 1));
        assert_eq!(*img.get_pixel(10, 10), W);
        assert_eq!(*img.get_pixel(18, 10), K);
        assert_eq!(*img.get_pixel(10, 2), K);
    }
}
