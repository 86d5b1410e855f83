//! The repeat harness's records and table (`scenario-bench`): each run of a scenario, in
//! real time through `freespace run` or in the lockstep under a drawn latency seed, becomes a
//! [`RunRecord`]; [`summarize`] folds them per scenario and kind into a [`ScenarioRow`]
//! (successes, contact, minimum clearance min and median, time to goal, the longest
//! standstill no stop reason explains, the stops by reason), and [`markdown_table`] writes
//! the table BENCHMARKS.md shows.

use std::fmt::Write as _;

use launcher::referee::{RefereeReport, Verdict};
use serde_json::Value;

use crate::lockstep::LockstepResult;

/// How a scenario was run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum RunKind {
    /// `freespace run --scenario NAME`, every service its own process, in real time
    RealTime,
    /// [`crate::lockstep::run_lockstep`] in simulated time, one latency seed
    Lockstep,
}

impl RunKind {
    /// The name in the table and the CSV.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::RealTime => "real time",
            Self::Lockstep => "lockstep",
        }
    }
}

/// How one run ended.
#[derive(Debug, Clone, PartialEq)]
pub enum RunOutcome {
    /// the referee found the criteria met
    Success,
    /// the referee found them not met, with why
    Failure(Vec<String>),
    /// the run ended before the referee decided
    Undecided,
    /// the run could not be judged (it did not start, or wrote no verdict), with why
    Error(String),
}

/// One run of one scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct RunRecord {
    /// the scenario's name
    pub scenario: String,
    /// how it ran
    pub kind: RunKind,
    /// the latency seed (lockstep) or the run's number (real time), from 1
    pub run: u32,
    /// the referee's decision
    pub outcome: RunOutcome,
    /// whether the footprint touched anything
    pub contact: bool,
    /// the smallest footprint clearance, metres
    pub min_clearance_m: Option<f64>,
    /// when the base entered the goal disc, scenario seconds
    pub time_to_goal_s: Option<f64>,
    /// the stops, by reason, in order
    pub stops: Vec<String>,
    /// the longest standstill no stop reason explains, seconds
    pub unexplained_standstill_s: Option<f64>,
    /// watchdog restarts (real time)
    pub restarts: u32,
}

impl RunRecord {
    fn from_report(scenario: &str, kind: RunKind, run: u32, report: &RefereeReport) -> Self {
        Self {
            scenario: scenario.to_owned(),
            kind,
            run,
            outcome: match &report.verdict {
                Verdict::Success => RunOutcome::Success,
                Verdict::Failure(why) => RunOutcome::Failure(why.clone()),
                Verdict::Undecided => RunOutcome::Undecided,
            },
            contact: report.first_contact.is_some(),
            min_clearance_m: report.min_clearance.as_ref().map(|c| c.distance_m),
            time_to_goal_s: report.time_to_goal_s,
            stops: report.stops.iter().map(|s| s.reason.clone()).collect(),
            unexplained_standstill_s: report.longest_unexplained_standstill.map(|s| s.duration_s),
            restarts: 0,
        }
    }

    /// A run that could not be judged, with why.
    pub fn error(scenario: &str, kind: RunKind, run: u32, why: String) -> Self {
        Self {
            scenario: scenario.to_owned(),
            kind,
            run,
            outcome: RunOutcome::Error(why),
            contact: false,
            min_clearance_m: None,
            time_to_goal_s: None,
            stops: Vec::new(),
            unexplained_standstill_s: None,
            restarts: 0,
        }
    }

    /// This run as one that could not be judged after all, with why (it left shared
    /// memory behind, say).
    pub fn with_error(mut self, why: String) -> Self {
        self.outcome = RunOutcome::Error(why);
        self
    }

    /// A lockstep run under latency seed `seed`.
    pub fn from_lockstep(r: &LockstepResult, seed: u32) -> Self {
        Self::from_report(&r.scenario, RunKind::Lockstep, seed, &r.report)
    }

    /// A real-time run from the verdict `freespace run --json` wrote (`Value::Null` when
    /// it wrote none) and the launcher's exit code.
    pub fn from_verdict_json(scenario: &str, run: u32, v: &Value, code: Option<i32>) -> Self {
        let r = &v["referee"];
        let outcome = match r["verdict"]["outcome"].as_str() {
            Some("success") => RunOutcome::Success,
            Some("failure") => RunOutcome::Failure(
                r["verdict"]["reasons"]
                    .as_array()
                    .map(|a| {
                        a.iter()
                            .filter_map(|x| x.as_str().map(str::to_owned))
                            .collect()
                    })
                    .unwrap_or_default(),
            ),
            Some("undecided") => RunOutcome::Undecided,
            _ => RunOutcome::Error(format!(
                "no verdict written (launcher exit code {})",
                code.map_or("none: killed".to_owned(), |c| c.to_string())
            )),
        };
        Self {
            scenario: scenario.to_owned(),
            kind: RunKind::RealTime,
            run,
            outcome,
            contact: v["collisions"].as_u64().is_some_and(|n| n > 0),
            min_clearance_m: r["min_clearance"]["distance_m"].as_f64(),
            time_to_goal_s: r["time_to_goal_s"].as_f64(),
            stops: r["stops"]
                .as_array()
                .map(|a| {
                    a.iter()
                        .filter_map(|s| s["reason"].as_str().map(str::to_owned))
                        .collect()
                })
                .unwrap_or_default(),
            unexplained_standstill_s: r["longest_unexplained_standstill"]["duration_s"].as_f64(),
            restarts: v["restarts"].as_u64().map_or(0, |n| n as u32),
        }
    }

    /// One line of the CSV ([`CSV_HEADER`]).
    pub fn csv_line(&self) -> String {
        let (outcome, why) = match &self.outcome {
            RunOutcome::Success => ("success", String::new()),
            RunOutcome::Failure(w) => ("failure", w.join("; ")),
            RunOutcome::Undecided => ("undecided", String::new()),
            RunOutcome::Error(w) => ("error", w.clone()),
        };
        let num = |x: Option<f64>| x.map_or(String::new(), |x| format!("{x:.3}"));
        let quote = |s: &str| format!("\"{}\"", s.replace('"', "\"\""));
        format!(
            "{},{},{},{},{},{},{},{},{},{},{}",
            self.scenario,
            self.kind.as_str(),
            self.run,
            outcome,
            u8::from(self.contact),
            num(self.min_clearance_m),
            num(self.time_to_goal_s),
            num(self.unexplained_standstill_s),
            self.restarts,
            quote(&self.stops.join("; ")),
            quote(&why),
        )
    }
}

/// The CSV's header line.
pub const CSV_HEADER: &str = "scenario,kind,run,outcome,contact,min_clearance_m,time_to_goal_s,unexplained_standstill_s,restarts,stops,why";

/// A standstill no stop reason explains is a defect past this, seconds (issue 19's target).
pub const UNEXPLAINED_STANDSTILL_LIMIT_S: f64 = 3.0;

/// Every run of one scenario of one kind.
#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioRow {
    /// the scenario
    pub scenario: String,
    /// how it ran
    pub kind: RunKind,
    /// runs
    pub runs: usize,
    /// runs the referee found a success
    pub successes: usize,
    /// runs with a contact
    pub contacts: usize,
    /// runs that could not be judged
    pub errors: usize,
    /// the smallest minimum clearance over the runs, metres
    pub clearance_min_m: Option<f64>,
    /// the median of the runs' minimum clearances, metres
    pub clearance_median_m: Option<f64>,
    /// the median time to the goal over the runs that reached it, seconds
    pub time_to_goal_median_s: Option<f64>,
    /// the longest standstill no stop reason explains over the runs, seconds
    pub unexplained_standstill_max_s: Option<f64>,
    /// runs with such a standstill longer than [`UNEXPLAINED_STANDSTILL_LIMIT_S`]
    pub unexplained_standstill_runs: usize,
    /// the stops over all runs, by reason, most frequent first
    pub stops: Vec<(String, usize)>,
    /// why the runs failed (the reason up to its first figure), most frequent first
    pub failures: Vec<(String, usize)>,
}

/// The median of `xs` (the mean of the middle two for an even count), `None` when empty.
pub fn median(xs: &mut [f64]) -> Option<f64> {
    if xs.is_empty() {
        return None;
    }
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    Some(if n % 2 == 1 {
        xs[n / 2]
    } else {
        0.5 * (xs[n / 2 - 1] + xs[n / 2])
    })
}

/// A failure reason without its figures, so that runs failing the same way count together
/// ("the goal was not reached within the time limit of 60 s (closest 1.42 m)" becomes
/// "the goal was not reached within the time limit").
pub fn failure_kind(reason: &str) -> String {
    let cut = reason
        .find(|c: char| c.is_ascii_digit() || c == '(' || c == '\'' || c == ':')
        .unwrap_or(reason.len());
    let head = reason[..cut].trim_end();
    let head = head.strip_suffix(" of").unwrap_or(head);
    head.trim_end().to_owned()
}

fn count_into(counts: &mut Vec<(String, usize)>, key: &str) {
    match counts.iter_mut().find(|(k, _)| k == key) {
        Some(e) => e.1 += 1,
        None => counts.push((key.to_owned(), 1)),
    }
}

/// Folds the records per (scenario, kind), in the order the scenarios first appear.
pub fn summarize(records: &[RunRecord]) -> Vec<ScenarioRow> {
    let mut keys: Vec<(String, RunKind)> = Vec::new();
    for r in records {
        if !keys.iter().any(|(s, k)| *s == r.scenario && *k == r.kind) {
            keys.push((r.scenario.clone(), r.kind));
        }
    }
    keys.into_iter()
        .map(|(scenario, kind)| {
            let runs: Vec<&RunRecord> = records
                .iter()
                .filter(|r| r.scenario == scenario && r.kind == kind)
                .collect();
            let mut clearances: Vec<f64> = runs.iter().filter_map(|r| r.min_clearance_m).collect();
            let mut goals: Vec<f64> = runs.iter().filter_map(|r| r.time_to_goal_s).collect();
            let (mut stops, mut failures) = (Vec::new(), Vec::new());
            for r in &runs {
                for s in &r.stops {
                    count_into(&mut stops, s);
                }
                match &r.outcome {
                    RunOutcome::Failure(why) => {
                        for w in why {
                            count_into(&mut failures, &failure_kind(w));
                        }
                    }
                    RunOutcome::Undecided => count_into(&mut failures, "undecided"),
                    RunOutcome::Error(w) => count_into(&mut failures, &format!("error: {w}")),
                    RunOutcome::Success => {}
                }
            }
            stops.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
            failures.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
            ScenarioRow {
                kind,
                runs: runs.len(),
                successes: runs
                    .iter()
                    .filter(|r| r.outcome == RunOutcome::Success)
                    .count(),
                contacts: runs.iter().filter(|r| r.contact).count(),
                errors: runs
                    .iter()
                    .filter(|r| matches!(r.outcome, RunOutcome::Error(_)))
                    .count(),
                clearance_min_m: clearances.iter().copied().reduce(f64::min),
                clearance_median_m: median(&mut clearances),
                time_to_goal_median_s: median(&mut goals),
                unexplained_standstill_max_s: runs
                    .iter()
                    .filter_map(|r| r.unexplained_standstill_s)
                    .reduce(f64::max),
                unexplained_standstill_runs: runs
                    .iter()
                    .filter(|r| {
                        r.unexplained_standstill_s
                            .is_some_and(|s| s > UNEXPLAINED_STANDSTILL_LIMIT_S)
                    })
                    .count(),
                stops,
                failures,
                scenario,
            }
        })
        .collect()
}

/// The rows as a Markdown table, one line per scenario and kind.
pub fn markdown_table(rows: &[ScenarioRow]) -> String {
    let mut out = String::from(
        "| scenario | kind | success | contact | min clearance: min / median (m) | time to goal, median (s) | unexplained standstill > 3 s (longest, s) | stops by reason (all runs) | failures |\n\
         |---|---|---|---|---|---|---|---|---|\n",
    );
    let m = |x: Option<f64>, digits: usize| x.map_or("-".to_owned(), |x| format!("{x:.digits$}"));
    let list = |xs: &[(String, usize)]| {
        if xs.is_empty() {
            "-".to_owned()
        } else {
            xs.iter()
                .map(|(k, n)| format!("{k} ×{n}"))
                .collect::<Vec<_>>()
                .join(", ")
        }
    };
    for r in rows {
        let _ = writeln!(
            out,
            "| {} | {} | {}/{} | {} | {} / {} | {} | {} ({}) | {} | {} |",
            r.scenario,
            r.kind.as_str(),
            r.successes,
            r.runs,
            r.contacts,
            m(r.clearance_min_m, 3),
            m(r.clearance_median_m, 3),
            m(r.time_to_goal_median_s, 1),
            r.unexplained_standstill_runs,
            m(r.unexplained_standstill_max_s, 1),
            list(&r.stops),
            list(&r.failures),
        );
    }
    out
}

/// The totals line under the table: successes, contacts and long standstills over every
/// row of each kind.
pub fn totals(rows: &[ScenarioRow]) -> String {
    let mut out = String::new();
    for kind in [RunKind::RealTime, RunKind::Lockstep] {
        let of: Vec<&ScenarioRow> = rows.iter().filter(|r| r.kind == kind).collect();
        if of.is_empty() {
            continue;
        }
        let runs: usize = of.iter().map(|r| r.runs).sum();
        let ok: usize = of.iter().map(|r| r.successes).sum();
        let all = of.iter().filter(|r| r.successes == r.runs).count();
        let contacts: usize = of.iter().map(|r| r.contacts).sum();
        let still: usize = of.iter().map(|r| r.unexplained_standstill_runs).sum();
        let _ = writeln!(
            out,
            "{}: {ok} of {runs} runs succeeded; {all} of {} scenarios in every run; {contacts} run(s) with contact; {still} run(s) with an unexplained standstill over 3 s",
            kind.as_str(),
            of.len()
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(
        scenario: &str,
        outcome: RunOutcome,
        clearance: f64,
        goal: Option<f64>,
        still: f64,
    ) -> RunRecord {
        RunRecord {
            scenario: scenario.to_owned(),
            kind: RunKind::Lockstep,
            run: 1,
            outcome,
            contact: false,
            min_clearance_m: Some(clearance),
            time_to_goal_s: goal,
            stops: vec!["commanded_stop: unknown_ahead".to_owned()],
            unexplained_standstill_s: Some(still),
            restarts: 0,
        }
    }

    #[test]
    fn the_rows_count_successes_and_take_medians_per_scenario() {
        let late = RunOutcome::Failure(vec![
            "the goal was not reached within the time limit of 60 s (closest 1.42 m)".into(),
        ]);
        let records = vec![
            rec("a", RunOutcome::Success, 0.30, Some(20.0), 0.5),
            rec("b", RunOutcome::Success, 0.10, Some(10.0), 0.0),
            rec("a", late.clone(), 0.10, None, 4.0),
            rec("a", RunOutcome::Success, 0.20, Some(24.0), 1.0),
            rec("a", late, 0.05, None, 3.5),
        ];
        let rows = summarize(&records);
        assert_eq!(rows.len(), 2);
        let a = &rows[0];
        assert_eq!((a.scenario.as_str(), a.runs, a.successes), ("a", 4, 2));
        assert_eq!(a.clearance_min_m, Some(0.05));
        assert!((a.clearance_median_m.unwrap() - 0.15).abs() < 1e-12);
        assert_eq!(a.time_to_goal_median_s, Some(22.0));
        assert_eq!(a.unexplained_standstill_max_s, Some(4.0));
        assert_eq!(a.unexplained_standstill_runs, 2);
        assert_eq!(
            a.stops,
            vec![("commanded_stop: unknown_ahead".to_owned(), 4)]
        );
        assert_eq!(
            a.failures,
            vec![(
                "the goal was not reached within the time limit".to_owned(),
                2
            )]
        );
        let table = markdown_table(&rows);
        assert!(
            table.contains("| a | lockstep | 2/4 | 0 | 0.050 / 0.150 | 22.0 | 2 (4.0) |"),
            "{table}"
        );
        assert!(
            totals(&rows).contains("3 of 5 runs succeeded; 1 of 2 scenarios in every run"),
            "{}",
            totals(&rows)
        );
    }

    #[test]
    fn a_real_time_verdict_is_read_and_a_missing_one_is_an_error() {
        let v: Value = serde_json::from_str(
            r#"{"collisions": 1, "restarts": 2, "referee": {
                "verdict": {"outcome": "failure", "reasons": ["collision with 'box'"]},
                "min_clearance": {"distance_m": 0.0}, "time_to_goal_s": null,
                "stops": [{"t_s": 0.0, "reason": "startup"}],
                "longest_unexplained_standstill": {"from_t_s": 3.0, "duration_s": 4.5}}}"#,
        )
        .unwrap();
        let r = RunRecord::from_verdict_json("x", 3, &v, Some(2));
        assert!(r.contact);
        assert_eq!(r.restarts, 2);
        assert_eq!(r.min_clearance_m, Some(0.0));
        assert_eq!(r.unexplained_standstill_s, Some(4.5));
        assert_eq!(r.stops, vec!["startup".to_owned()]);
        assert_eq!(
            r.outcome,
            RunOutcome::Failure(vec!["collision with 'box'".into()])
        );
        let none = RunRecord::from_verdict_json("x", 4, &Value::Null, None);
        assert_eq!(
            none.outcome,
            RunOutcome::Error("no verdict written (launcher exit code none: killed)".into())
        );
        assert!(none.csv_line().starts_with("x,real time,4,error,0,,,,0,"));
    }

    #[test]
    fn median_of_even_and_odd_counts() {
        assert_eq!(median(&mut []), None);
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
    }

    #[test]
    fn failure_kinds_drop_the_figures() {
        assert_eq!(
            failure_kind("no standstill of 1 s within 1.5 m of 'wall' within the time limit"),
            "no standstill"
        );
        assert_eq!(
            failure_kind("clearance 0.031 m below the minimum"),
            "clearance"
        );
    }
}
