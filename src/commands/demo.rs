//! `pipescout demo`: render the embedded synthetic pipe, then survey it. Headless when
//! there is no terminal.

use crate::profile::Profile;
use crate::synth::{synthesize, SynthOptions};
use std::path::PathBuf;

pub fn run(
    run_dir: Option<PathBuf>,
    log: Option<PathBuf>,
    record: Option<PathBuf>,
    record_overlay: bool,
    model: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    let profile = Profile::demo();
    let dir = run_dir.unwrap_or_else(|| {
        std::env::temp_dir().join(format!("pipescout-demo-{}", std::process::id()))
    });
    if !dir.join("run.csv").exists() {
        eprintln!("rendering the demo pipe into {} ...", dir.display());
        let s = synthesize(&profile, &dir, &SynthOptions::default())?;
        eprintln!(
            "  {} frames, {} joints, {:.1} s",
            s.frames, s.joints, s.seconds
        );
    }
    let (summary, log) = super::survey::run(super::survey::SurveyArgs {
        profile: &profile,
        model,
        detector: None,
        source: &dir.display().to_string(),
        log,
        log_dir: PathBuf::from("logs"),
        record,
        record_overlay,
        drive_m_s: None,
        inject: None,
        defects: super::DefectModel::Shipped,
        progress: true,
    })?;
    super::survey::print_summary(&summary, &log);
    Ok(())
}

/// `pipescout demo` as the command line gives it.
pub struct DemoCommand {
    pub headless: bool,
    pub run_dir: Option<PathBuf>,
    pub log: Option<PathBuf>,
    pub record: Option<PathBuf>,
    pub record_overlay: bool,
    pub model: Option<PathBuf>,
    pub full_speed: bool,
}

/// Run `pipescout demo`: headless without a terminal (or with `--headless`), else the
/// operator's console on the demo pipe and the simulated robot.
pub fn command(c: DemoCommand) -> anyhow::Result<()> {
    if c.headless || !crate::tui::runner::have_terminal() {
        return run(
            c.run_dir,
            c.log,
            c.record,
            c.record_overlay,
            c.model.as_deref(),
        );
    }
    let model = match &c.model {
        Some(p) => Some((
            crate::perception::model::Model::load(p)?,
            p.display().to_string(),
        )),
        None => None,
    };
    let profile = Profile::demo();
    let keys = profile.keys.with_user_config()?;
    let log = match c.log {
        Some(l) => l,
        None => crate::surveylog::new_default_log_path(
            std::path::Path::new("logs"),
            &profile.pipe.name,
            chrono::Utc::now(),
        )?,
    };
    let opts = crate::tui::demo::DemoOptions {
        seed: 1,
        log: Some(log.clone()),
        record: c.record.clone(),
        record_overlay: c.record_overlay,
        full_speed: c.full_speed,
        model,
    };
    let stats = crate::tui::demo::run_demo(&profile, keys, &opts)?;
    crate::tui::runner::report_latency(&stats);
    eprintln!("log: {}", log.display());
    if let Some(r) = c.record {
        eprintln!(
            "recorded run: {} (pipescout replay {} --run {})",
            r.display(),
            log.display(),
            r.display()
        );
    }
    Ok(())
}
