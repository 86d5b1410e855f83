//! The serial head source against a pseudo-terminal: the test writes `$HEAD` lines on the
//! master side as the microcontroller would, the source reads the slave like a real serial
//! device. Times passed to the source are simulated; the only real-time wait is a generous
//! guard (30 s) against a lost byte hanging the test.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::os::fd::OwnedFd;
use std::time::{Duration, Instant};

use ipc_types::HeadQuality;
use nix::pty::openpty;
use nix::sys::termios::{cfmakeraw, tcgetattr, tcsetattr, SetArg};
use user_input::protocol::{voltage_to_adc, FrameError, HeadFrame};
use user_input::source::{HeadSource, SerialSource, SourceEvent, SourceProblem};
use user_input::{HeadCalibration, HeadProcessor, QualityConfig};

const MS: u64 = 1_000_000;
const GUARD: Duration = Duration::from_secs(30);

struct Line {
    master: Option<OwnedFd>,
    _slave: OwnedFd,
    source: SerialSource,
    path: String,
}

impl Line {
    fn open() -> Self {
        let pty = openpty(None, None).expect("openpty");
        for fd in [&pty.master, &pty.slave] {
            let mut t = tcgetattr(fd).expect("tcgetattr");
            cfmakeraw(&mut t);
            tcsetattr(fd, SetArg::TCSANOW, &t).expect("tcsetattr");
        }
        let path = nix::unistd::ttyname(&pty.slave)
            .expect("ttyname")
            .to_string_lossy()
            .into_owned();
        let source = SerialSource::open(&path, 115_200).expect("open the source on the pty");
        Self {
            master: Some(pty.master),
            _slave: pty.slave,
            source,
            path,
        }
    }

    fn write(&self, bytes: &[u8]) {
        let master = self.master.as_ref().expect("master open");
        let mut rest = bytes;
        while !rest.is_empty() {
            let n = nix::unistd::write(master, rest).expect("write the master");
            rest = &rest[n..];
        }
    }

    /// Polls the source at `now_ns` until `pred` holds for the events collected.
    fn poll_until(
        &mut self,
        now_ns: u64,
        pred: impl Fn(&[SourceEvent]) -> bool,
    ) -> Vec<SourceEvent> {
        let start = Instant::now();
        let mut out = Vec::new();
        loop {
            self.source.poll(now_ns, &mut out);
            if pred(&out) {
                return out;
            }
            assert!(start.elapsed() < GUARD, "events so far: {out:#?}");
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

fn readings(events: &[SourceEvent]) -> Vec<[f64; 2]> {
    events
        .iter()
        .filter_map(|e| match e {
            SourceEvent::Reading { voltage_v, .. } => Some(*voltage_v),
            SourceEvent::Problem { .. } => None,
        })
        .collect()
}

fn problems(events: &[SourceEvent]) -> Vec<SourceProblem> {
    events
        .iter()
        .filter_map(|e| match e {
            SourceEvent::Problem { problem, .. } => Some(problem.clone()),
            SourceEvent::Reading { .. } => None,
        })
        .collect()
}

fn frame(seq: u16, pitch_v: f64, roll_v: f64) -> String {
    HeadFrame {
        seq,
        adc: [voltage_to_adc(pitch_v), voltage_to_adc(roll_v)],
    }
    .encode()
}

#[test]
fn lines_through_the_pty_become_readings_and_commands() {
    let mut line = Line::open();
    let cal = HeadCalibration::default();
    let mut processor = HeadProcessor::new(&cal, QualityConfig::default());
    // the head tilted 25 deg to the left: 2.5 + 1.7 * sin(25 deg)
    let roll_v = 2.5 + 1.7 * 25f64.to_radians().sin();
    let mut t = 1_000 * MS;
    for seq in 0..100u16 {
        t += 20 * MS;
        line.write(frame(seq, 2.5, roll_v).as_bytes());
        let events = line.poll_until(t, |e| !readings(e).is_empty());
        assert!(problems(&events).is_empty(), "{events:?}");
        for e in events {
            if let SourceEvent::Reading {
                stamp_ns,
                voltage_v,
            } = e
            {
                assert_eq!(stamp_ns, t, "stamped on arrival");
                processor.push(stamp_ns, voltage_v).unwrap();
            }
        }
    }
    let out = processor.output(t);
    assert_eq!(out.quality, HeadQuality::Good);
    // within an ADC count of the voltage: about 0.01 of the command
    assert!((out.turn_cmd - 0.5).abs() < 0.02, "{out:?}");
    assert_eq!(out.forward_cmd, 0.0);
}

#[test]
fn garbage_bad_checksums_split_lines_and_gaps_over_the_pty() {
    let mut line = Line::open();
    let t = 5_000 * MS;
    // connected mid-line: the tail of a line, then a good one
    line.write(b"2048,2048*5A\r\n");
    line.write(frame(10, 2.5, 2.5).as_bytes());
    let ev = line.poll_until(t, |e| readings(e).len() == 1);
    assert!(
        matches!(&problems(&ev)[..], [SourceProblem::Frame(FrameError::Garbage { bytes, .. })] if bytes.starts_with("2048,2048*5A")),
        "{ev:?}"
    );
    // a line split over two writes (and two polls)
    let whole = frame(11, 3.0, 2.0);
    let (a, b) = whole.as_bytes().split_at(9);
    line.write(a);
    std::thread::sleep(Duration::from_millis(20));
    let mut ev = Vec::new();
    line.source.poll(t, &mut ev);
    assert!(ev.is_empty(), "half a line is nothing yet: {ev:?}");
    line.write(b);
    let ev = line.poll_until(t, |e| readings(e).len() == 1);
    let v = readings(&ev)[0];
    assert!(
        (v[0] - 3.0).abs() < 0.002 && (v[1] - 2.0).abs() < 0.002,
        "{v:?}"
    );
    // a corrupted checksum
    let bad = frame(12, 2.5, 2.5).replacen("HEAD,12", "HEAD,13", 1);
    line.write(bad.as_bytes());
    let ev = line.poll_until(t, |e| !problems(e).is_empty());
    assert!(
        matches!(
            &problems(&ev)[..],
            [SourceProblem::Frame(FrameError::ChecksumMismatch { .. })]
        ),
        "{ev:?}"
    );
    assert!(readings(&ev).is_empty());
    // seq 12 was lost (the bad line), 13 and 14 as well: a gap of 3 before 15
    line.write(frame(15, 2.5, 2.5).as_bytes());
    let ev = line.poll_until(t, |e| readings(e).len() == 1);
    match &problems(&ev)[..] {
        [SourceProblem::Gap(g)] => assert_eq!((g.expected, g.found, g.missing), (12, 15, 3)),
        other => panic!("expected one gap, got {other:?}"),
    }
    // the gap is still a reading: the frame itself was fine
    assert_eq!(readings(&ev).len(), 1);
}

#[test]
fn a_closed_line_is_reported_and_the_stream_goes_lost() {
    let mut line = Line::open();
    let cal = HeadCalibration::default();
    let mut processor = HeadProcessor::new(&cal, QualityConfig::default());
    let mut t = 1_000 * MS;
    for seq in 0..10u16 {
        t += 20 * MS;
        line.write(frame(seq, 2.5, 2.5).as_bytes());
        for e in line.poll_until(t, |e| !readings(e).is_empty()) {
            if let SourceEvent::Reading {
                stamp_ns,
                voltage_v,
            } = e
            {
                processor.push(stamp_ns, voltage_v).unwrap();
            }
        }
    }
    assert_eq!(processor.output(t).quality, HeadQuality::Good);
    // the microcontroller goes away
    line.master = None;
    t += 20 * MS;
    let ev = line.poll_until(t, |e| !problems(e).is_empty());
    match &problems(&ev)[..] {
        [SourceProblem::Link { port, .. }] => assert_eq!(port, &line.path),
        other => panic!("expected a link problem, got {other:?}"),
    }
    assert!(!line.source.is_open());
    for e in &ev {
        if let SourceEvent::Problem { stamp_ns, .. } = e {
            processor.mark_rejected(*stamp_ns);
        }
    }
    assert_eq!(processor.output(t).quality, HeadQuality::Degraded);
    // nothing more arrives; the reopen attempts fail quietly (the pty is gone)
    let mut ev = Vec::new();
    for _ in 0..5 {
        t += 400 * MS;
        line.source.poll(t, &mut ev);
    }
    assert!(readings(&ev).is_empty(), "{ev:?}");
    let out = processor.output(t);
    assert_eq!(out.quality, HeadQuality::Lost);
    assert_eq!((out.forward_cmd, out.turn_cmd), (0.0, 0.0));
}
