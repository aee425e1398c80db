//! `pipescout replay --headless LOG`: a survey log's events as text, one line each, without a
//! terminal (over SSH into a file, in a script): at the survey's own pace (`--pace`) or as
//! fast as they print. The run a log names in its header is found when `--run` is not given.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::surveylog::{read_log, Record};

/// The run directory a log's header names (`source`), if it is one that exists here.
pub fn run_named_by(records: &[Record], log: &Path) -> Option<PathBuf> {
    let source = records.iter().find_map(|r| match r {
        Record::Header {
            source: Some(s), ..
        } => Some(s.clone()),
        _ => None,
    })?;
    let direct = PathBuf::from(&source);
    // A relative source was relative to where the survey ran; try beside the log too.
    let candidates = [
        direct.clone(),
        log.parent().unwrap_or(Path::new(".")).join(&direct),
    ];
    candidates.into_iter().find(|p| p.join("run.csv").is_file())
}

/// One line for an event, `None` for what is not one (poses, actuator snapshots).
pub fn describe(r: &Record) -> Option<(f64, String)> {
    Some(match r {
        Record::Header {
            profile,
            started_at,
            source,
            ..
        } => (
            0.0,
            format!(
                "survey of {profile} started {started_at}{}",
                source
                    .as_deref()
                    .map(|s| format!(" from {s}"))
                    .unwrap_or_default()
            ),
        ),
        Record::Origin {
            t_s,
            chainage_m,
            manhole,
            ..
        } => (
            *t_s,
            format!(
                "start at {chainage_m:.2} m{}",
                manhole
                    .as_deref()
                    .map(|m| format!(" ({m})"))
                    .unwrap_or_default()
            ),
        ),
        Record::Joint {
            t_s,
            chainage_m,
            count,
            how,
            ..
        } => (
            *t_s,
            format!(
                "joint {count} at {chainage_m:.2} m{}",
                how.as_deref()
                    .filter(|h| *h != "detected")
                    .map(|h| format!(" ({h})"))
                    .unwrap_or_default()
            ),
        ),
        Record::Manhole {
            t_s,
            id,
            chainage_m,
            correction_m,
            ..
        } => (
            *t_s,
            format!(
                "manhole {id} at {chainage_m:.2} m{}",
                correction_m
                    .filter(|c| *c != 0.0)
                    .map(|c| format!(", corrected {c:+.2} m"))
                    .unwrap_or_default()
            ),
        ),
        Record::Defect {
            t_s,
            class,
            code,
            chainage_m,
            confidence,
            clock,
            ..
        } => (
            *t_s,
            format!(
                "defect {code} {class} at {chainage_m:.2} m{} ({:.0} %)",
                clock
                    .map(|c| format!(", {c:.0} o'clock"))
                    .unwrap_or_default(),
                confidence * 100.0
            ),
        ),
        Record::Fault { t_s, device, fault } => (*t_s, format!("FAULT {device}: {fault}")),
        Record::Refused {
            t_s,
            device,
            command,
            reason,
        } => (*t_s, format!("refused {device} {command}: {reason}")),
        Record::Operator { t_s, action } => (*t_s, format!("operator: {action}")),
        Record::Summary {
            frames,
            joints,
            manholes,
            defects,
            final_chainage_m,
            ..
        } => (
            f64::NAN,
            format!(
                "survey done: {frames} frames, {joints} joints, {manholes} manholes, {defects} \
                 defects, final chainage {final_chainage_m:.2} m"
            ),
        ),
        _ => return None,
    })
}

/// Print the log's events; with `pace`, each when its `t_s` comes.
pub fn run(log: &Path, run: Option<&Path>, pace: bool, out: &mut dyn Write) -> anyhow::Result<()> {
    let contents = read_log(log)?;
    let run = run
        .map(Path::to_path_buf)
        .or_else(|| run_named_by(&contents.records, log));
    writeln!(
        out,
        "replay of {} ({} records{}){}",
        log.display(),
        contents.records.len(),
        if contents.torn_tail {
            ", last line torn"
        } else {
            ""
        },
        run.map(|r| format!("; run {}", r.display()))
            .unwrap_or_default()
    )?;
    let start = Instant::now();
    let mut last_t = 0.0f64;
    for r in &contents.records {
        let Some((t_s, line)) = describe(r) else {
            continue;
        };
        let t = if t_s.is_finite() { t_s } else { last_t };
        if pace {
            let due = Duration::from_secs_f64(t.max(0.0));
            if let Some(wait) = due.checked_sub(start.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        last_t = t;
        writeln!(out, "{t:>9.2} s  {line}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_print_one_line_each_and_poses_do_not() {
        let pose = Record::pose(1, 0.1, 0.5);
        assert!(describe(&pose).is_none());
        let j = Record::Joint {
            frame: 30,
            t_s: 3.0,
            chainage_m: 2.01,
            count: 1,
            how: Some("inserted".into()),
        };
        assert_eq!(
            describe(&j),
            Some((3.0, "joint 1 at 2.01 m (inserted)".into()))
        );
    }

    #[test]
    fn the_run_a_log_names_is_found_beside_it() {
        let dir = tempfile::tempdir().unwrap();
        let run = dir.path().join("runs/demo");
        std::fs::create_dir_all(&run).unwrap();
        std::fs::write(run.join("run.csv"), "frame,t_s,odometry_m\n").unwrap();
        let header = Record::Header {
            tool: "pipescout".into(),
            version: "0".into(),
            profile: "demo".into(),
            started_at: "now".into(),
            source: Some("runs/demo".into()),
            detector: None,
            model: None,
            robot: None,
            frame_size: None,
        };
        let log = dir.path().join("log.jsonl");
        assert_eq!(run_named_by(&[header], &log), Some(run));
    }
}
