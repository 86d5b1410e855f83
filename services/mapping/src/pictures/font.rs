//! A tiny bitmap font for labels: 5x7 glyphs (capitals and digits 7 rows high, lowercase
//! with 2 rows of descender) in a 6 x 10 pixel cell, drawn at an integer scale.
//!
//! Covers ASCII digits, `A-Z`, `a-z`, space and `. , - = ( ) : / + % _ ' ! ? < > * #`.
//! Any other character is drawn as a hollow box, so a missing glyph shows instead of
//! vanishing.

use image::{Rgb, RgbImage};

/// Columns of a glyph's bitmap, pixels at scale 1.
pub const GLYPH_WIDTH_PX: u32 = 5;
/// Rows of a glyph's bitmap (7 above the baseline, 2 of descender), pixels at scale 1.
pub const GLYPH_HEIGHT_PX: u32 = 9;
/// Horizontal advance from one character to the next, pixels at scale 1.
pub const ADVANCE_PX: u32 = 6;
/// Height of one line of text, pixels at scale 1.
pub const LINE_HEIGHT_PX: u32 = 10;

/// One glyph: 9 rows, bit 4 the leftmost column.
pub type Glyph = [u8; GLYPH_HEIGHT_PX as usize];

/// Builds a glyph from rows of `#` (ink) and `.` (paper); missing rows are blank.
const fn g(rows: &[&str]) -> Glyph {
    let mut out = [0u8; GLYPH_HEIGHT_PX as usize];
    let mut r = 0;
    while r < rows.len() && r < out.len() {
        let b = rows[r].as_bytes();
        let mut c = 0;
        let mut bits = 0u8;
        while c < b.len() && c < GLYPH_WIDTH_PX as usize {
            bits <<= 1;
            if b[c] == b'#' {
                bits |= 1;
            }
            c += 1;
        }
        out[r] = bits;
        r += 1;
    }
    out
}

const MISSING: Glyph = g(&[
    "#####", "#...#", "#...#", "#...#", "#...#", "#...#", "#####",
]);

#[rustfmt::skip]
const GLYPHS: &[(char, Glyph)] = &[
    (' ', g(&[])),
    ('0', g(&[".###.", "#...#", "#..##", "#.#.#", "##..#", "#...#", ".###."])),
    ('1', g(&["..#..", ".##..", "..#..", "..#..", "..#..", "..#..", ".###."])),
    ('2', g(&[".###.", "#...#", "....#", "...#.", "..#..", ".#...", "#####"])),
    ('3', g(&["#####", "...#.", "..#..", "...#.", "....#", "#...#", ".###."])),
    ('4', g(&["...#.", "..##.", ".#.#.", "#..#.", "#####", "...#.", "...#."])),
    ('5', g(&["#####", "#....", "####.", "....#", "....#", "#...#", ".###."])),
    ('6', g(&["..##.", ".#...", "#....", "####.", "#...#", "#...#", ".###."])),
    ('7', g(&["#####", "....#", "...#.", "..#..", ".#...", ".#...", ".#..."])),
    ('8', g(&[".###.", "#...#", "#...#", ".###.", "#...#", "#...#", ".###."])),
    ('9', g(&[".###.", "#...#", "#...#", ".####", "....#", "...#.", ".##.."])),
    ('A', g(&[".###.", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"])),
    ('B', g(&["####.", "#...#", "#...#", "####.", "#...#", "#...#", "####."])),
    ('C', g(&[".###.", "#...#", "#....", "#....", "#....", "#...#", ".###."])),
    ('D', g(&["###..", "#..#.", "#...#", "#...#", "#...#", "#..#.", "###.."])),
    ('E', g(&["#####", "#....", "#....", "####.", "#....", "#....", "#####"])),
    ('F', g(&["#####", "#....", "#....", "####.", "#....", "#....", "#...."])),
    ('G', g(&[".###.", "#...#", "#....", "#.###", "#...#", "#...#", ".####"])),
    ('H', g(&["#...#", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"])),
    ('I', g(&[".###.", "..#..", "..#..", "..#..", "..#..", "..#..", ".###."])),
    ('J', g(&["..###", "...#.", "...#.", "...#.", "...#.", "#..#.", ".##.."])),
    ('K', g(&["#...#", "#..#.", "#.#..", "##...", "#.#..", "#..#.", "#...#"])),
    ('L', g(&["#....", "#....", "#....", "#....", "#....", "#....", "#####"])),
    ('M', g(&["#...#", "##.##", "#.#.#", "#.#.#", "#...#", "#...#", "#...#"])),
    ('N', g(&["#...#", "#...#", "##..#", "#.#.#", "#..##", "#...#", "#...#"])),
    ('O', g(&[".###.", "#...#", "#...#", "#...#", "#...#", "#...#", ".###."])),
    ('P', g(&["####.", "#...#", "#...#", "####.", "#....", "#....", "#...."])),
    ('Q', g(&[".###.", "#...#", "#...#", "#...#", "#.#.#", "#..#.", ".##.#"])),
    ('R', g(&["####.", "#...#", "#...#", "####.", "#.#..", "#..#.", "#...#"])),
    ('S', g(&[".####", "#....", "#....", ".###.", "....#", "....#", "####."])),
    ('T', g(&["#####", "..#..", "..#..", "..#..", "..#..", "..#..", "..#.."])),
    ('U', g(&["#...#", "#...#", "#...#", "#...#", "#...#", "#...#", ".###."])),
    ('V', g(&["#...#", "#...#", "#...#", "#...#", "#...#", ".#.#.", "..#.."])),
    ('W', g(&["#...#", "#...#", "#...#", "#.#.#", "#.#.#", "#.#.#", ".#.#."])),
    ('X', g(&["#...#", "#...#", ".#.#.", "..#..", ".#.#.", "#...#", "#...#"])),
    ('Y', g(&["#...#", "#...#", ".#.#.", "..#..", "..#..", "..#..", "..#.."])),
    ('Z', g(&["#####", "....#", "...#.", "..#..", ".#...", "#....", "#####"])),
    ('a', g(&[".....", ".....", ".###.", "....#", ".####", "#...#", ".####"])),
    ('b', g(&["#....", "#....", "####.", "#...#", "#...#", "#...#", "####."])),
    ('c', g(&[".....", ".....", ".###.", "#....", "#....", "#...#", ".###."])),
    ('d', g(&["....#", "....#", ".####", "#...#", "#...#", "#...#", ".####"])),
    ('e', g(&[".....", ".....", ".###.", "#...#", "#####", "#....", ".###."])),
    ('f', g(&["..##.", ".#..#", ".#...", "###..", ".#...", ".#...", ".#..."])),
    ('g', g(&[".....", ".....", ".####", "#...#", "#...#", "#...#", ".####", "....#", ".###."])),
    ('h', g(&["#....", "#....", "#.##.", "##..#", "#...#", "#...#", "#...#"])),
    ('i', g(&["..#..", ".....", ".##..", "..#..", "..#..", "..#..", ".###."])),
    ('j', g(&["...#.", ".....", "..##.", "...#.", "...#.", "...#.", "...#.", "#..#.", ".##.."])),
    ('k', g(&["#....", "#....", "#..#.", "#.#..", "##...", "#.#..", "#..#."])),
    ('l', g(&[".##..", "..#..", "..#..", "..#..", "..#..", "..#..", ".###."])),
    ('m', g(&[".....", ".....", "##.#.", "#.#.#", "#.#.#", "#.#.#", "#.#.#"])),
    ('n', g(&[".....", ".....", "#.##.", "##..#", "#...#", "#...#", "#...#"])),
    ('o', g(&[".....", ".....", ".###.", "#...#", "#...#", "#...#", ".###."])),
    ('p', g(&[".....", ".....", "####.", "#...#", "#...#", "#...#", "####.", "#....", "#...."])),
    ('q', g(&[".....", ".....", ".####", "#...#", "#...#", "#...#", ".####", "....#", "....#"])),
    ('r', g(&[".....", ".....", "#.##.", "##..#", "#....", "#....", "#...."])),
    ('s', g(&[".....", ".....", ".####", "#....", ".###.", "....#", "####."])),
    ('t', g(&[".#...", ".#...", "###..", ".#...", ".#...", ".#..#", "..##."])),
    ('u', g(&[".....", ".....", "#...#", "#...#", "#...#", "#..##", ".##.#"])),
    ('v', g(&[".....", ".....", "#...#", "#...#", "#...#", ".#.#.", "..#.."])),
    ('w', g(&[".....", ".....", "#...#", "#...#", "#.#.#", "#.#.#", ".#.#."])),
    ('x', g(&[".....", ".....", "#...#", ".#.#.", "..#..", ".#.#.", "#...#"])),
    ('y', g(&[".....", ".....", "#...#", "#...#", "#...#", "#...#", ".####", "....#", ".###."])),
    ('z', g(&[".....", ".....", "#####", "...#.", "..#..", ".#...", "#####"])),
    ('.', g(&[".....", ".....", ".....", ".....", ".....", ".##..", ".##.."])),
    (',', g(&[".....", ".....", ".....", ".....", ".....", ".##..", ".##..", "..#..", ".#..."])),
    ('-', g(&[".....", ".....", ".....", "#####", ".....", ".....", "....."])),
    ('=', g(&[".....", ".....", "#####", ".....", "#####", ".....", "....."])),
    ('(', g(&["...#.", "..#..", ".#...", ".#...", ".#...", "..#..", "...#."])),
    (')', g(&[".#...", "..#..", "...#.", "...#.", "...#.", "..#..", ".#..."])),
    (':', g(&[".....", ".##..", ".##..", ".....", ".##..", ".##..", "....."])),
    ('/', g(&[".....", "....#", "...#.", "..#..", ".#...", "#....", "....."])),
    ('+', g(&[".....", "..#..", "..#..", "#####", "..#..", "..#..", "....."])),
    ('%', g(&["##...", "##..#", "...#.", "..#..", ".#...", "#..##", "...##"])),
    ('_', g(&[".....", ".....", ".....", ".....", ".....", ".....", ".....", "#####"])),
    ('\'', g(&["..#..", "..#..", ".#..."])),
    ('!', g(&["..#..", "..#..", "..#..", "..#..", "..#..", ".....", "..#.."])),
    ('?', g(&[".###.", "#...#", "....#", "...#.", "..#..", ".....", "..#.."])),
    ('<', g(&["...#.", "..#..", ".#...", "#....", ".#...", "..#..", "...#."])),
    ('>', g(&[".#...", "..#..", "...#.", "....#", "...#.", "..#..", ".#..."])),
    ('*', g(&[".....", "#.#.#", ".###.", "#####", ".###.", "#.#.#", "....."])),
    ('#', g(&[".#.#.", ".#.#.", "#####", ".#.#.", "#####", ".#.#.", ".#.#."])),
];

/// The glyph of `c`, or `None` when the font has none (it is then drawn as a hollow box).
pub fn glyph(c: char) -> Option<&'static Glyph> {
    GLYPHS.iter().find(|(k, _)| *k == c).map(|(_, g)| g)
}

/// Size of `text` drawn at `scale` (one line), pixels: `(width, height)`. The width
/// leaves out the blank column after the last character.
pub fn text_size_px(text: &str, scale: u32) -> (u32, u32) {
    let n = u32::try_from(text.chars().count()).unwrap_or(u32::MAX);
    let width = if n == 0 {
        0
    } else {
        n.saturating_mul(ADVANCE_PX)
            .saturating_sub(ADVANCE_PX - GLYPH_WIDTH_PX)
    };
    (
        width.saturating_mul(scale),
        GLYPH_HEIGHT_PX.saturating_mul(scale),
    )
}

/// Draws `text` (one line) with its top left corner at (`x_px`, `y_px`), each font pixel
/// a `scale` x `scale` square. Whatever falls outside `img` is clipped; a scale of 0
/// draws nothing.
pub fn draw_text(
    img: &mut RgbImage,
    x_px: i64,
    y_px: i64,
    text: &str,
    scale: u32,
    colour: Rgb<u8>,
) {
    if scale == 0 {
        return;
    }
    let s = i64::from(scale);
    let (w, h) = (i64::from(img.width()), i64::from(img.height()));
    let mut x0 = x_px;
    for c in text.chars() {
        if x0 >= w {
            break;
        }
        let g = glyph(c).unwrap_or(&MISSING);
        for (r, bits) in g.iter().enumerate() {
            for col in 0..GLYPH_WIDTH_PX {
                if bits & (1 << (GLYPH_WIDTH_PX - 1 - col)) == 0 {
                    continue;
                }
                let px = x0.saturating_add(i64::from(col) * s);
                let py = y_px.saturating_add(r as i64 * s);
                for yy in py.max(0)..py.saturating_add(s).min(h) {
                    for xx in px.max(0)..px.saturating_add(s).min(w) {
                        // both within 0..u32::MAX by the bounds above
                        img.put_pixel(xx as u32, yy as u32, colour);
                    }
                }
            }
        }
        x0 = x0.saturating_add(i64::from(ADVANCE_PX) * s);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const INK: Rgb<u8> = Rgb([0, 0, 0]);
    const PAPER: Rgb<u8> = Rgb([255, 255, 255]);

    fn render(text: &str, scale: u32) -> RgbImage {
        let (w, h) = text_size_px(text, scale);
        let mut img = RgbImage::from_pixel(w.max(1), h.max(1), PAPER);
        draw_text(&mut img, 0, 0, text, scale, INK);
        img
    }

    #[test]
    fn every_needed_character_has_its_own_glyph() {
        let needed =
            "0123456789ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz.,-=():/+%_'!?<>*# ";
        for c in needed.chars() {
            assert!(glyph(c).is_some(), "no glyph for {c:?}");
        }
        // no two characters look the same (space is the only blank one)
        for (i, (a, ga)) in GLYPHS.iter().enumerate() {
            for (b, gb) in &GLYPHS[i + 1..] {
                assert_ne!(ga, gb, "{a:?} and {b:?} look the same");
            }
            if *a != ' ' {
                assert!(ga.iter().any(|&r| r != 0), "{a:?} is blank");
            }
        }
        // the table has each character once
        let mut keys: Vec<char> = GLYPHS.iter().map(|(k, _)| *k).collect();
        keys.sort_unstable();
        keys.dedup();
        assert_eq!(keys.len(), GLYPHS.len());
    }

    #[test]
    fn glyph_bits_follow_the_pattern() {
        // '1': the stem is in the middle column, the foot is three wide
        let one = glyph('1').unwrap();
        assert_eq!(one[0], 0b00100);
        assert_eq!(one[6], 0b01110);
        // 'L' at scale 2: the stem's top left pixel and the foot's right end are ink,
        // the top right is paper
        let img = render("L", 2);
        assert_eq!(img.dimensions(), (10, 18));
        assert_eq!(*img.get_pixel(0, 0), INK);
        assert_eq!(*img.get_pixel(1, 1), INK);
        assert_eq!(*img.get_pixel(9, 13), INK);
        assert_eq!(*img.get_pixel(9, 0), PAPER);
    }

    #[test]
    fn text_is_laid_out_left_to_right() {
        assert_eq!(text_size_px("", 3), (0, 27));
        assert_eq!(text_size_px("ab", 1), (11, 9));
        let ab = render("ab", 1);
        let a = render("a", 1);
        let b = render("b", 1);
        for y in 0..9 {
            for x in 0..5 {
                assert_eq!(ab.get_pixel(x, y), a.get_pixel(x, y));
                assert_eq!(ab.get_pixel(x + 6, y), b.get_pixel(x, y));
            }
            assert_eq!(*ab.get_pixel(5, y), PAPER, "the gap column is blank");
        }
    }

    #[test]
    fn an_unknown_character_is_a_box_and_clipping_never_panics() {
        let img = render("\u{e9}", 1);
        assert_eq!(*img.get_pixel(0, 0), INK);
        assert_eq!(*img.get_pixel(2, 2), PAPER);
        let mut small = RgbImage::from_pixel(4, 4, PAPER);
        draw_text(&mut small, -7, -3, "w1=1.00 m", 3, INK);
        draw_text(&mut small, i64::MAX - 5, i64::MIN + 5, "x", 2, INK);
        draw_text(&mut small, 2, 2, "text", 0, INK);
        draw_text(&mut small, 3, 3, "h1=open", 1, INK);
    }
}
