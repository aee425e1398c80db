//! `pipescout report --log LOG --profile P --out DIR [--standard en13508|pacp]`: the client's
//! survey report from a finished log. Reads the log and the profile, builds the report model
//! (`report::build_report`) and writes each export into DIR; says which chainages it used
//! (the smoothed ones when the log came from `pipescout relocalize`).

use crate::profile::Profile;
use crate::report::{self, build_report, Report, ReportOptions, Standard};
use crate::surveylog::read_log;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// What the command was asked.
#[derive(Debug, Clone)]
pub struct ReportArgs {
    pub log: PathBuf,
    pub out: PathBuf,
    pub standard: Standard,
    pub operator: Option<String>,
}

/// What was written.
#[derive(Debug, Clone)]
pub struct ReportWritten {
    pub files: Vec<PathBuf>,
    pub segments: usize,
    pub observations: usize,
    pub chainages: String,
}

/// Build the report of `args.log` under `profile` and write its exports into `args.out`.
pub fn run(profile: &Profile, args: &ReportArgs) -> Result<ReportWritten> {
    let contents = read_log(&args.log)?;
    let opts = ReportOptions {
        standard: args.standard,
        operator: args.operator.clone(),
        log_name: args.log.display().to_string(),
    };
    let report = build_report(&contents.records, profile, &opts)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("{}: cannot make the report directory", args.out.display()))?;
    let mut files = Vec::new();
    let mut put = |name: &str, text: &str| -> Result<()> {
        let path = args.out.join(name);
        write_file(&path, text)?;
        files.push(path);
        Ok(())
    };
    if report.standard == Standard::En13508 {
        put(
            "isybau.xml",
            &report::write_isybau(&report).map_err(anyhow::Error::msg)?,
        )?;
        put(
            "en13508-2.txt",
            &report::write_en13508_text(&report).map_err(anyhow::Error::msg)?,
        )?;
    }
    if report.standard == Standard::Pacp {
        let dir = args.out.join("pacp");
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("{}: cannot make the directory", dir.display()))?;
        for (name, text) in report::write_pacp_tables(&report).map_err(anyhow::Error::msg)? {
            put(&format!("pacp/{name}"), &text)?;
        }
    }
    put(
        "observations.csv",
        &report::write_observations_csv(&report).map_err(anyhow::Error::msg)?,
    )?;
    put("report.geojson", &report::write_geojson(&report))?;
    // Snapshot paths in the log are relative to the log's directory (or absolute).
    let log_dir = args.log.parent().unwrap_or(Path::new(".")).to_path_buf();
    let read = |p: &str| std::fs::read(log_dir.join(p)).ok();
    put(
        "report.html",
        &report::write_html(&report, &read).map_err(anyhow::Error::msg)?,
    )?;
    Ok(ReportWritten {
        files,
        segments: report.segments.len(),
        observations: observation_count(&report),
        chainages: report.chainages.describe(),
    })
}

fn observation_count(r: &Report) -> usize {
    r.segments.iter().map(|s| s.observations.len()).sum()
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    std::fs::write(path, text).with_context(|| format!("{}: cannot write", path.display()))
}
