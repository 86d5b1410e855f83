//! The public stereo pairs in `tests/data/stereo/`: every manifest pair loads with the sizes,
//! GT ranges and evaluation regions the manifest and READMEs give, every file matches
//! `SHA256SUMS`, and `MatcherConfig::plain()` reproduces the baseline's numpy-SAD9 figures.
//!
//! No SHA-256 crate is a dependency, so this file carries a small FIPS 180-4 implementation,
//! itself checked against the standard's test vectors; test code only.

use stereo::eval::{self, Manifest};
use stereo::matcher::{MatcherConfig, StereoMatcher};

/// Pixels in each pair's evaluation region: the `nonocc px` column of
/// `middlebury2001_2003/README.md`, and the count of finite GT for motorcycle_q (no mask).
/// `scripts/opencv_baseline.py` reports the same `eval_px`.
const EVAL_PX: [(&str, usize); 5] = [
    ("tsukuba", 85_438),
    ("venus", 147_513),
    ("teddy", 147_651),
    ("cones", 143_926),
    ("motorcycle_q", 343_274),
];

/// numpy-SAD9 on teddy in `shared/bench/opencv_baseline.md` (and reproduced by
/// `scripts/opencv_baseline.py --numpy-sad`): bad2 and bad2 with invalid counted as bad, %.
const TEDDY_SAD9_BAD2_PCT: f64 = 17.51;
const TEDDY_SAD9_BAD2_INV_BAD_PCT: f64 = 20.17;

fn data() -> std::path::PathBuf {
    eval::checkout_data_dir()
}

#[test]
fn every_manifest_pair_loads_as_described() {
    let root = data();
    let manifest = Manifest::load(&root).unwrap();
    let names: Vec<_> = manifest.pairs.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(
        names,
        EVAL_PX.iter().map(|(n, _)| *n).collect::<Vec<_>>(),
        "the pairs changed: update EVAL_PX"
    );
    for (entry, (_, eval_px)) in manifest.pairs.iter().zip(EVAL_PX) {
        let p = eval::load_pair(&root, entry).unwrap();
        let n = entry.width * entry.height;
        assert_eq!(
            (p.width, p.height),
            (entry.width, entry.height),
            "{}",
            p.name
        );
        assert_eq!(p.left_rgb.len(), n * 3, "{}", p.name);
        assert_eq!(p.right_rgb.len(), n * 3, "{}", p.name);
        assert_eq!((p.gt_px.len(), p.mask.len()), (n, n), "{}", p.name);
        assert_eq!(p.ndisp, entry.ndisp);

        let known: Vec<f32> = p.gt_px.iter().copied().filter(|g| g.is_finite()).collect();
        assert!(p.gt_px.iter().all(|g| g.is_finite() || *g == f32::INFINITY));
        let min = known.iter().copied().fold(f32::INFINITY, f32::min);
        let max = known.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        assert_eq!(f64::from(min), entry.gt_min, "{} gt_min", p.name);
        assert_eq!(f64::from(max), entry.gt_max, "{} gt_max", p.name);
        assert!(
            max < entry.ndisp as f32,
            "{}: GT beyond the search range",
            p.name
        );
        let frac = known.len() as f64 / n as f64;
        assert!(
            (frac - entry.gt_valid_frac).abs() < 5e-4,
            "{}: known GT share {frac}, manifest {}",
            p.name,
            entry.gt_valid_frac
        );

        assert_eq!(p.eval_px(), eval_px, "{} evaluation region", p.name);
        assert!(p.eval_px() > 0);
        for (g, m) in p.gt_px.iter().zip(&p.mask) {
            assert!(!m || g.is_finite(), "{}: region pixel without GT", p.name);
        }
        // The GT itself as the estimate scores perfectly.
        let m = eval::metrics(&p.gt_px, &p).unwrap();
        assert_eq!(
            (m.bad1_pct, m.bad2_pct, m.invalid_pct, m.mae_px),
            (0.0, 0.0, 0.0, 0.0)
        );
        assert_eq!(m.eval_px, eval_px);
    }
}

#[test]
fn pfm_gt_reads_with_the_middlebury_layout() {
    let root = data();
    let (w, h, v) =
        eval::read_pfm(&root.join("middlebury2014_skimage/motorcycle/disp0GT.pfm")).unwrap();
    assert_eq!((w, h), (741, 500));
    assert_eq!(v.iter().filter(|x| x.is_infinite()).count(), 27_226);
    assert!(v.iter().all(|x| !x.is_nan()));
}

#[test]
fn every_data_file_matches_sha256sums() {
    let root = data();
    let sums = std::fs::read_to_string(root.join("SHA256SUMS")).unwrap();
    let mut listed = std::collections::BTreeSet::new();
    for line in sums.lines().filter(|l| !l.trim().is_empty()) {
        let (hash, name) = line.split_once("  ").unwrap();
        let name = name.trim_start_matches("./");
        let bytes = std::fs::read(root.join(name)).unwrap();
        assert_eq!(hex(&sha256(&bytes)), hash, "{name}");
        listed.insert(name.to_string());
    }
    // Every PNG/PFM in the folder is listed (documentation files are not).
    let mut stack = vec![root.clone()];
    while let Some(dir) = stack.pop() {
        for e in std::fs::read_dir(&dir).unwrap() {
            let path = e.unwrap().path();
            if path.is_dir() {
                stack.push(path);
            } else if matches!(
                path.extension().and_then(|x| x.to_str()),
                Some("png" | "pfm" | "npz")
            ) {
                let rel = path
                    .strip_prefix(&root)
                    .unwrap()
                    .to_string_lossy()
                    .into_owned();
                assert!(listed.contains(&rel), "{rel} is not in SHA256SUMS");
            }
        }
    }
    assert_eq!(listed.len(), 27);
}

#[test]
fn plain_matcher_reproduces_numpy_sad9_on_teddy() {
    let root = data();
    let manifest = Manifest::load(&root).unwrap();
    let entry = manifest.pair("teddy", &root.join("manifest.json")).unwrap();
    let p = eval::load_pair(&root, entry).unwrap();
    let cfg = MatcherConfig {
        num_disparities: p.ndisp,
        threads: 1,
        ..MatcherConfig::plain()
    };
    let mut m = StereoMatcher::new(cfg, p.width as u32, p.height as u32).unwrap();
    let mut out = vec![0.0f32; p.width * p.height];
    m.compute_into(&p.left_rgb, &p.right_rgb, &mut out).unwrap();
    let s = eval::metrics(&out, &p).unwrap();
    assert!(
        (s.bad2_pct - TEDDY_SAD9_BAD2_PCT).abs() < 0.1,
        "bad2 {:.2} % vs numpy-SAD9 {TEDDY_SAD9_BAD2_PCT} % ({s:?})",
        s.bad2_pct
    );
    assert!(
        (s.bad2_inv_bad_pct - TEDDY_SAD9_BAD2_INV_BAD_PCT).abs() < 0.1,
        "bad2 inv=bad {:.2} % vs numpy-SAD9 {TEDDY_SAD9_BAD2_INV_BAD_PCT} % ({s:?})",
        s.bad2_inv_bad_pct
    );
}

// ----------------------------------------------------------------- SHA-256 (FIPS 180-4)

const K: [u32; 64] = [
    0x428a2f98, 0x71374491, 0xb5c0fbcf, 0xe9b5dba5, 0x3956c25b, 0x59f111f1, 0x923f82a4, 0xab1c5ed5,
    0xd807aa98, 0x12835b01, 0x243185be, 0x550c7dc3, 0x72be5d74, 0x80deb1fe, 0x9bdc06a7, 0xc19bf174,
    0xe49b69c1, 0xefbe4786, 0x0fc19dc6, 0x240ca1cc, 0x2de92c6f, 0x4a7484aa, 0x5cb0a9dc, 0x76f988da,
    0x983e5152, 0xa831c66d, 0xb00327c8, 0xbf597fc7, 0xc6e00bf3, 0xd5a79147, 0x06ca6351, 0x14292967,
    0x27b70a85, 0x2e1b2138, 0x4d2c6dfc, 0x53380d13, 0x650a7354, 0x766a0abb, 0x81c2c92e, 0x92722c85,
    0xa2bfe8a1, 0xa81a664b, 0xc24b8b70, 0xc76c51a3, 0xd192e819, 0xd6990624, 0xf40e3585, 0x106aa070,
    0x19a4c116, 0x1e376c08, 0x2748774c, 0x34b0bcb5, 0x391c0cb3, 0x4ed8aa4a, 0x5b9cca4f, 0x682e6ff3,
    0x748f82ee, 0x78a5636f, 0x84c87814, 0x8cc70208, 0x90befffa, 0xa4506ceb, 0xbef9a3f7, 0xc67178f2,
];

fn sha256(data: &[u8]) -> [u8; 32] {
    let mut h: [u32; 8] = [
        0x6a09e667, 0xbb67ae85, 0x3c6ef372, 0xa54ff53a, 0x510e527f, 0x9b05688c, 0x1f83d9ab,
        0x5be0cd19,
    ];
    let mut msg = data.to_vec();
    msg.push(0x80);
    while msg.len() % 64 != 56 {
        msg.push(0);
    }
    msg.extend_from_slice(&((data.len() as u64) * 8).to_be_bytes());
    for block in msg.chunks_exact(64) {
        let mut w = [0u32; 64];
        for (i, c) in block.chunks_exact(4).enumerate() {
            w[i] = u32::from_be_bytes([c[0], c[1], c[2], c[3]]);
        }
        for i in 16..64 {
            let s0 = w[i - 15].rotate_right(7) ^ w[i - 15].rotate_right(18) ^ (w[i - 15] >> 3);
            let s1 = w[i - 2].rotate_right(17) ^ w[i - 2].rotate_right(19) ^ (w[i - 2] >> 10);
            w[i] = w[i - 16]
                .wrapping_add(s0)
                .wrapping_add(w[i - 7])
                .wrapping_add(s1);
        }
        let [mut a, mut b, mut c, mut d, mut e, mut f, mut g, mut hh] = h;
        for i in 0..64 {
            let s1 = e.rotate_right(6) ^ e.rotate_right(11) ^ e.rotate_right(25);
            let ch = (e & f) ^ (!e & g);
            let t1 = hh
                .wrapping_add(s1)
                .wrapping_add(ch)
                .wrapping_add(K[i])
                .wrapping_add(w[i]);
            let s0 = a.rotate_right(2) ^ a.rotate_right(13) ^ a.rotate_right(22);
            let maj = (a & b) ^ (a & c) ^ (b & c);
            let t2 = s0.wrapping_add(maj);
            hh = g;
            g = f;
            f = e;
            e = d.wrapping_add(t1);
            d = c;
            c = b;
            b = a;
            a = t1.wrapping_add(t2);
        }
        for (x, y) in h.iter_mut().zip([a, b, c, d, e, f, g, hh]) {
            *x = x.wrapping_add(y);
        }
    }
    let mut out = [0u8; 32];
    for (o, v) in out.chunks_exact_mut(4).zip(h) {
        o.copy_from_slice(&v.to_be_bytes());
    }
    out
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn sha256_matches_the_standard_vectors() {
    assert_eq!(
        hex(&sha256(b"")),
        "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
    );
    assert_eq!(
        hex(&sha256(b"abc")),
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    );
    // Two blocks after padding, and a long message (FIPS 180-2 appendix B.2 and B.3).
    assert_eq!(
        hex(&sha256(
            b"abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"
        )),
        "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1"
    );
    assert_eq!(
        hex(&sha256(&vec![b'a'; 1_000_000])),
        "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0"
    );
}
