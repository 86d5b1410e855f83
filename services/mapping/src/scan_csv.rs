//! The polar scan as a Hokuyo-URG-style CSV, for the comparison with a laser (thesis 3.4).

use std::io::Write;

use ipc_types::DistanceMap;

/// Writes `angle_rad,range_m` lines, one per polar bin from right to left, after a header
/// line. The angle is the bin's centre in `base` (left positive); a bin without an obstacle
/// has range `inf`.
pub fn write_urg_csv<W: Write>(map: &DistanceMap, mut out: W) -> std::io::Result<()> {
    writeln!(out, "angle_rad,range_m")?;
    for (i, r) in map.polar_range_m.iter().enumerate() {
        let angle = map.polar_start_rad + (i as f32 + 0.5) * map.polar_bin_rad;
        if r.is_finite() {
            writeln!(out, "{angle:.6},{r:.4}")?;
        } else {
            writeln!(out, "{angle:.6},inf")?;
        }
    }
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_line_per_bin_with_inf_for_none() {
        let mut map = DistanceMap {
            polar_start_rad: -1.0,
            polar_bin_rad: 0.01,
            ..DistanceMap::default()
        };
        map.polar_range_m[0] = 2.5;
        let mut buf = Vec::new();
        write_urg_csv(&map, &mut buf).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), ipc_types::POLAR_BINS + 1);
        assert_eq!(lines[0], "angle_rad,range_m");
        assert_eq!(lines[1], "-0.995000,2.5000");
        assert_eq!(lines[2], "-0.985000,inf");
    }
}
