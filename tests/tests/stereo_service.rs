//! The stereo stage over real processes: disparity maps flow for the frames, carrying the
//! frame's geometry and source stamp, and malformed frames are rejected without a crash.

#![allow(clippy::expect_used)] // test helpers: a panic is how a test fails

use std::time::{Duration, Instant};

use freespace_tests::{base_config, kind, leftover_files, observer_node, serial, TestRun};
use iceoryx2::prelude::*;
use ipc_types::{
    DisparityFrameHeader, Header, StereoFrameHeader, DISPARITY_INVALID, PIXEL_FORMAT_RGB8,
    STEREO_DISPARITY, STEREO_FRAME,
};
use service_runtime::{monotonic_ns, open_slice_topic, open_topic};

const WAIT: Duration = Duration::from_secs(30);

fn stereo_service() -> &'static str {
    "[[service]]\nname = \"stereo\"\nbin = \"freespace-stereo\"\n\n[stereo]\n[stereo.matcher]\nnum_disparities = 32\n"
}

#[test]
fn disparity_flows_and_malformed_frames_are_rejected() {
    let _g = serial();
    let mut run = TestRun::start("stereo", &base_config(stereo_service(), ""), &[]);
    run.wait_event(0, WAIT, |e| {
        kind(e) == "service_started" && e["service"] == "stereo"
    });
    let node = observer_node(&run.prefix);
    let disp_svc = open_slice_topic::<u16, DisparityFrameHeader>(&node, &STEREO_DISPARITY)
        .expect("open stereo/disparity");
    let disp = disp_svc.subscriber_builder().create().expect("subscribe");
    let frame_svc =
        open_slice_topic::<u8, StereoFrameHeader>(&node, &STEREO_FRAME).expect("open stereo/frame");
    // a second publisher on the frame topic, sending garbage
    let bad = frame_svc
        .publisher_builder()
        .initial_max_slice_len(100)
        .allocation_strategy(AllocationStrategy::Static)
        .create()
        .expect("garbage publisher");

    let start = Instant::now();
    let mut maps = 0;
    let mut garbage_sent = 0;
    let mut last_source = 0u64;
    while maps < 12 {
        assert!(start.elapsed() < WAIT, "only {maps} disparity maps");
        if garbage_sent < 5 && maps >= 2 {
            let mut s = bad.loan_slice_uninit(100).expect("loan");
            for b in s.payload_mut() {
                b.write(7);
            }
            // SAFETY: every byte was written above.
            let mut s = unsafe { s.assume_init() };
            let now = monotonic_ns();
            *s.user_header_mut() = StereoFrameHeader {
                header: Header::new(garbage_sent, now, now),
                width_px: 320,
                height_px: 240,
                pixel_format: PIXEL_FORMAT_RGB8,
                rectified: 1,
                geometry: ipc_types::StereoGeometry {
                    fx_px: f32::NAN,
                    ..Default::default()
                },
                has_pose: 0,
                pose_in_world: [0.0; 3],
            };
            s.send().expect("send garbage");
            garbage_sent += 1;
        }
        match disp.receive().expect("receive") {
            Some(s) => {
                let h = *s.user_header();
                h.validate(s.payload().len())
                    .expect("valid disparity header");
                assert_eq!((h.width_px, h.height_px), (320, 240));
                assert_eq!(h.num_disparities, 32);
                assert!(
                    h.header.source_stamp_ns > last_source,
                    "source stamps advance"
                );
                assert!(h.header.source_stamp_ns <= h.header.stamp_ns);
                last_source = h.header.source_stamp_ns;
                let valid = s
                    .payload()
                    .iter()
                    .filter(|&&d| d != DISPARITY_INVALID)
                    .count();
                let density = valid as f64 / s.payload().len() as f64;
                assert!(
                    density > 0.3,
                    "a textured sim scene gives a dense map ({density:.2})"
                );
                let max_q4 = 32u16 << 4;
                assert!(
                    s.payload()
                        .iter()
                        .all(|&d| d == DISPARITY_INVALID || d < max_q4),
                    "disparities lie inside the searched range"
                );
                maps += 1;
            }
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    assert_eq!(garbage_sent, 5);
    run.poll_events();
    assert!(
        !run.events
            .iter()
            .any(|e| kind(e) == "service_exited" && e["service"] == "stereo"),
        "stereo must survive malformed frames: {:#?}",
        run.events
    );
    drop(bad);
    drop(frame_svc);
    drop(disp);
    drop(disp_svc);
    drop(node);
    assert_eq!(run.stop(Duration::from_secs(15)), Some(0));
    let left = leftover_files(&run.prefix);
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn distance_maps_flow_through_stereo_and_mapping() {
    let _g = serial();
    let services = format!(
        "{}\n[[service]]\nname = \"mapping\"\nbin = \"freespace-mapping\"\n\n[mapping]\n",
        stereo_service()
    );
    let mut run = TestRun::start("mapping", &base_config(&services, ""), &[]);
    run.wait_event(0, WAIT, |e| {
        kind(e) == "service_started" && e["service"] == "mapping"
    });
    let node = observer_node(&run.prefix);
    let svc = open_topic::<ipc_types::DistanceMap>(&node, &ipc_types::MAP_DISTANCE)
        .expect("open map/distance");
    let sub = svc.subscriber_builder().create().expect("subscribe");
    let start = Instant::now();
    let (mut maps, mut with_gap) = (0, 0);
    let mut widths = Vec::new();
    while maps < 10 {
        assert!(start.elapsed() < WAIT, "only {maps} distance maps");
        match sub.receive().expect("receive") {
            Some(m) => {
                m.validate().expect("valid distance map");
                assert!(
                    m.header.source_stamp_ns > 0 && m.header.source_stamp_ns <= m.header.stamp_ns
                );
                let fs = &m.freespaces[..m.freespace_count as usize];
                // the corridor scenario: a 1.0 m gap between two boxes ahead
                if fs.iter().any(|f| (0.75..=1.25).contains(&f.width_m)) {
                    with_gap += 1;
                }
                widths.push(fs.iter().map(|f| f.width_m).collect::<Vec<_>>());
                maps += 1;
            }
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    assert!(
        with_gap >= 5,
        "the 1.0 m gap was seen in {with_gap} of 10 maps: {widths:?}"
    );
    drop(sub);
    drop(svc);
    drop(node);
    assert_eq!(run.stop(Duration::from_secs(15)), Some(0));
    let left = leftover_files(&run.prefix);
    assert!(left.is_empty(), "left behind: {left:?}");
}

#[test]
fn a_raw_distorted_sim_rig_is_rectified_before_stereo() {
    let _g = serial();
    // barrel distortion on both lenses and a rotated right camera: without rectification
    // the rows would not correspond and block matching would find little
    let cfg = base_config(stereo_service(), "")
        + "\n[capture.rectify]\nsim_raw = { distortion = [-0.25, 0.02, 0.0, 0.0, 0.0], right_rotation_deg = [0.3, 0.0, 0.5] }\n";
    let mut run = TestRun::start("rectify", &cfg, &[]);
    run.wait_event(0, WAIT, |e| {
        kind(e) == "service_started" && e["service"] == "stereo"
    });
    let node = observer_node(&run.prefix);
    let svc = open_slice_topic::<u16, DisparityFrameHeader>(&node, &STEREO_DISPARITY)
        .expect("open stereo/disparity");
    let sub = svc.subscriber_builder().create().expect("subscribe");
    let start = Instant::now();
    let mut densities = Vec::new();
    while densities.len() < 5 {
        assert!(start.elapsed() < WAIT, "only {} maps", densities.len());
        match sub.receive().expect("receive") {
            Some(s) => {
                let h = *s.user_header();
                h.validate(s.payload().len()).expect("valid");
                let valid = s
                    .payload()
                    .iter()
                    .filter(|&&d| d != DISPARITY_INVALID)
                    .count();
                densities.push(valid as f64 / s.payload().len() as f64);
            }
            None => std::thread::sleep(Duration::from_millis(5)),
        }
    }
    let mean = densities.iter().sum::<f64>() / densities.len() as f64;
    assert!(mean > 0.3, "rectified pairs match densely: {densities:?}");
    drop(sub);
    drop(svc);
    drop(node);
    assert_eq!(run.stop(Duration::from_secs(15)), Some(0));
    assert!(leftover_files(&run.prefix).is_empty());
}
