//! Topic names, service sizes and the safety deadlines every process agrees on.
//!
//! Shared memory is reserved for the worst case: a publisher preallocates
//! `max_subscribers * (buffer + borrowed) + history + loaned` samples, so the frame topics
//! are sized deliberately. A 640x480 stereo frame is 1,843,200 B of payload; `stereo/frame`
//! queues 8 per subscriber (the stereo service catches up on a backlog of young frames after
//! a scheduling gap: 8 frames are 267 ms of a 30 Hz camera, past the 250 ms frame-age limit,
//! so a deeper queue would only hold frames that are skipped anyway): 4 subscribers x
//! (8 + 1), no history and 2 loaned = 38 samples, 70,041,600 B (70.0 MB) per frame
//! publisher, 140 MB with two publishers during a hot-swap. `stereo/disparity` (0.6 MB) keeps 2: 14 samples, 8.6 MB.

/// Sizing of one publish-subscribe service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TopicQos {
    /// topic (service) name
    pub name: &'static str,
    /// most publishers at once; at least 2 so a hot-swap can run old and new side by side
    pub max_publishers: usize,
    /// most subscribers at once
    pub max_subscribers: usize,
    /// samples a subscriber's queue holds (the oldest is overwritten: safe overflow)
    pub subscriber_buffer: usize,
    /// samples a subscriber may hold at once
    pub subscriber_borrowed: usize,
    /// samples a late subscriber receives on connect
    pub history: usize,
    /// samples a publisher may hold loaned at once
    pub publisher_loaned: usize,
}

/// `stereo/frame`: left + right RGB8, from capture.
pub const STEREO_FRAME: TopicQos = TopicQos {
    name: "freespace/stereo/frame",
    max_publishers: 2,
    max_subscribers: 4,
    subscriber_buffer: 8,
    subscriber_borrowed: 1,
    history: 0,
    publisher_loaned: 2,
};

/// `stereo/disparity`: u16 disparity, from stereo.
pub const STEREO_DISPARITY: TopicQos = TopicQos {
    name: "freespace/stereo/disparity",
    max_publishers: 2,
    max_subscribers: 4,
    subscriber_buffer: 2,
    subscriber_borrowed: 1,
    history: 0,
    publisher_loaned: 2,
};

/// `map/distance`: distance map with freespaces, from mapping.
pub const MAP_DISTANCE: TopicQos = TopicQos {
    name: "freespace/map/distance",
    max_publishers: 2,
    max_subscribers: 6,
    subscriber_buffer: 2,
    subscriber_borrowed: 1,
    history: 0,
    publisher_loaned: 2,
};

/// `map/local`: the fused local map (25.7 kB), from estimation, for observers (the
/// snapshot, the recorder); history 1 so a late observer sees the newest at once.
pub const MAP_LOCAL: TopicQos = TopicQos {
    name: "freespace/map/local",
    max_publishers: 2,
    max_subscribers: 4,
    subscriber_buffer: 2,
    subscriber_borrowed: 1,
    history: 1,
    publisher_loaned: 2,
};

/// `input/head`: head-sensor readings and commands, from user-input.
pub const INPUT_HEAD: TopicQos = TopicQos {
    name: "freespace/input/head",
    max_publishers: 2,
    max_subscribers: 6,
    subscriber_buffer: 8,
    subscriber_borrowed: 2,
    history: 0,
    publisher_loaned: 2,
};

/// `control/drive`: drive commands, from estimation (or a test fixture).
pub const CONTROL_DRIVE: TopicQos = TopicQos {
    name: "freespace/control/drive",
    max_publishers: 2,
    max_subscribers: 6,
    subscriber_buffer: 4,
    subscriber_borrowed: 2,
    history: 0,
    publisher_loaned: 2,
};

/// `chair/state`: applied command, stop reason, odometry, from actuation.
pub const CHAIR_STATE: TopicQos = TopicQos {
    name: "freespace/chair/state",
    max_publishers: 2,
    max_subscribers: 8,
    subscriber_buffer: 4,
    subscriber_borrowed: 2,
    history: 1,
    publisher_loaned: 2,
};

/// `system/health`: per-service state, from the launcher.
pub const SYSTEM_HEALTH: TopicQos = TopicQos {
    name: "freespace/system/health",
    max_publishers: 2,
    max_subscribers: 8,
    subscriber_buffer: 4,
    subscriber_borrowed: 2,
    history: 1,
    publisher_loaned: 2,
};

/// `system/heartbeat`: one sample per service cycle, to the launcher. Every service
/// publishes here, so it allows many publishers.
pub const SYSTEM_HEARTBEAT: TopicQos = TopicQos {
    name: "freespace/system/heartbeat",
    max_publishers: 24,
    max_subscribers: 2,
    subscriber_buffer: 64,
    subscriber_borrowed: 2,
    history: 0,
    publisher_loaned: 2,
};

/// `fault/request`: service-assisted fault injection, from the launcher to the services.
/// Only used in a run with fault injection on; no history, so a restarted instance never
/// inherits its predecessor's fault.
pub const FAULT_REQUEST: TopicQos = TopicQos {
    name: "freespace/fault/request",
    max_publishers: 2,
    max_subscribers: 24,
    subscriber_buffer: 4,
    subscriber_borrowed: 1,
    history: 0,
    publisher_loaned: 2,
};

/// Request-response service of the launcher (`freespace status`, `restart`, ...).
pub const LAUNCHER_CONTROL: &str = "freespace/launcher/control";

/// Every publish-subscribe topic, for tools that list them.
pub const ALL_TOPICS: [TopicQos; 10] = [
    STEREO_FRAME,
    STEREO_DISPARITY,
    MAP_DISTANCE,
    MAP_LOCAL,
    INPUT_HEAD,
    CONTROL_DRIVE,
    CHAIR_STATE,
    SYSTEM_HEALTH,
    SYSTEM_HEARTBEAT,
    FAULT_REQUEST,
];

/// Nanoseconds per millisecond.
pub const NS_PER_MS: u64 = 1_000_000;

/// The actuator applies a command only if it arrived within this period.
pub const DEADMAN_NS: u64 = 100 * NS_PER_MS;
/// The actuator applies a command only if its source frame is younger than this.
pub const STALENESS_NS: u64 = 250 * NS_PER_MS;
/// The actuator needs a `system/health` at most this old (health comes at 10 Hz).
pub const HEALTH_FRESH_NS: u64 = 300 * NS_PER_MS;
/// A service whose last heartbeat is older than this is hung.
pub const HEARTBEAT_DEADLINE_NS: u64 = 150 * NS_PER_MS;
/// Period of a service's heartbeat (25 Hz, over the required 20 Hz).
pub const HEARTBEAT_PERIOD_NS: u64 = 40 * NS_PER_MS;
/// Period of `system/health` when nothing changes (10 Hz).
pub const HEALTH_PERIOD_NS: u64 = 100 * NS_PER_MS;
/// Period of `chair/state` (50 Hz).
pub const CHAIR_STATE_PERIOD_NS: u64 = 20 * NS_PER_MS;

/// Environment variable through which the launcher gives every child the run's iceoryx2
/// prefix.
pub const ENV_IOX2_PREFIX: &str = "FREESPACE_IOX2_PREFIX";
/// Environment variable with the service's name as the launcher knows it (heartbeats).
pub const ENV_SERVICE_NAME: &str = "FREESPACE_SERVICE_NAME";
/// Environment variable with the path of the scenario file of the run.
pub const ENV_SCENARIO: &str = "FREESPACE_SCENARIO";
/// Environment variable that turns the services' fault-injection hook on (`1`); the
/// launcher sets it only in a run with `[launcher] fault_injection = true` or
/// `freespace run --fault-injection`.
pub const ENV_FAULT_INJECTION: &str = "FREESPACE_FAULT_INJECTION";
/// Environment variable with the run's config file.
pub const ENV_CONFIG: &str = "FREESPACE_CONFIG";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_are_unique_and_hot_swap_capable() {
        for (i, a) in ALL_TOPICS.iter().enumerate() {
            assert!(a.max_publishers >= 2, "{} cannot hot-swap", a.name);
            for b in &ALL_TOPICS[i + 1..] {
                assert_ne!(a.name, b.name);
            }
        }
    }

    #[test]
    fn deadlines_are_ordered() {
        const { assert!(HEARTBEAT_PERIOD_NS * 3 <= HEARTBEAT_DEADLINE_NS + HEARTBEAT_PERIOD_NS) };
        const { assert!(DEADMAN_NS < STALENESS_NS) };
        const { assert!(HEALTH_PERIOD_NS * 2 < HEALTH_FRESH_NS) };
    }

    /// The shared memory a `stereo/frame` publisher reserves at 640x480, as documented at
    /// the top of this module (and in ARCHITECTURE.md).
    #[test]
    fn stereo_frame_reservation_is_the_documented_one() {
        let q = STEREO_FRAME;
        let samples = q.max_subscribers * (q.subscriber_buffer + q.subscriber_borrowed)
            + q.history
            + q.publisher_loaned;
        assert_eq!(samples, 38);
        assert_eq!(samples * 640 * 480 * 3 * 2, 70_041_600);
    }
}
