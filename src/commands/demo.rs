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
