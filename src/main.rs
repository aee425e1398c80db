//! The pipescout command line. This file only parses arguments and hands them to the
//! library (`pipescout::commands`); all the work lives there. Each subcommand's arguments
//! are one struct whose `run` converts them for the library and prints the one-line summary
//! a person reads; [`run`] only picks the struct.

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

use pipescout::commands as cmd;
use pipescout::tune::looks::LookCause;

#[derive(Parser)]
#[command(name = "pipescout", version, about = "Survey a sewer pipe with a robot: where it is, what is wrong, and drive it.", long_about = None)]
struct Cli {
    /// More log output on stderr (repeat for more).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The arm's forward and inverse kinematics (docs/arm.md).
    Arm(ArmArgs),
    /// Check pipe profiles and print a summary of each.
    Profile(ProfileArgs),
    /// Render a synthetic recorded run of a profile's pipe (frames, run.csv, labels, truth).
    Synth(SynthArgs),
    /// Survey a pipe: localize along it from the camera, write the survey log.
    Survey(SurveyArgs),
    /// Train the joint keypoints and the manhole classifier from labelled runs.
    Train(TrainArgs),
    /// Search detection thresholds on runs with truth (features cached once), validate on
    /// a held-out run, write the tuned profile.
    Tune(TuneArgs),
    /// Measure speed on one core: with --run, the whole `survey --headless` of a recorded run
    /// stage by stage, beside an actual `survey --headless` of it; without, per-stage and
    /// whole-pipeline speed on synthetic frames held in memory (320×240 and 720×576).
    Bench(BenchArgs),
    /// Single-frame joint detection against labels.csv, with the Hough sweep of the paper's
    /// Table 1 beside it.
    DetectEval(DetectEvalArgs),
    /// Start the simulated robot alone on pty pairs and print its port names (Ctrl-C ends).
    SimHw(SimHwArgs),
    /// Score a survey log against a run's ground truth (MAE, % within L, joint F1, manholes).
    Eval(EvalArgs),
    /// Re-estimate a finished survey with all its evidence (smoothing: each chainage uses
    /// what was seen after it too) and write the result as a new log.
    Relocalize(RelocalizeArgs),
    /// Make the client's survey report from a finished log: per-segment observations in
    /// EN 13508-2 or PACP codes, exchange files (ISYBAU XML, EN 13508-2 text, PACP tables),
    /// CSV, GeoJSON and an HTML report.
    Report(ReportArgs),
    /// Print one JSON line per image: joint, circle, features kept, manhole score.
    Inspect(InspectArgs),
    /// Run the whole thing on the embedded synthetic pipe and simulated robot.
    Demo(DemoArgs),
    /// Calibrate the camera from photos of a chessboard: K, distortion, reprojection errors.
    Calibrate(CalibrateArgs),
    /// Play a survey log back in the operator's console (pause, step, speed, seek).
    Replay(ReplayArgs),
}

#[derive(clap::Args)]
struct ArmArgs {
    #[command(subcommand)]
    action: ArmAction,
}

#[derive(clap::Args)]
struct ProfileArgs {
    #[command(subcommand)]
    action: ProfileAction,
}

#[derive(clap::Args)]
struct SynthArgs {
    /// Pipe profile (TOML); default: the embedded demo pipe.
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Output run directory (created; must not already hold a run).
    #[arg(long)]
    out: PathBuf,
    /// Random seed (same seed, same run).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Pipe look: concrete, clay, plastic, brick or random (default: the profile's).
    #[arg(long)]
    look: Option<String>,
    /// Odometry: drift, exact or none (default: the profile's).
    #[arg(long)]
    odometry: Option<String>,
    /// What the pipe varies: plain (joints at k·L, equal chambers, camera on the axis)
    /// or world (rocker pipes, laterals, water, debris, a tilted camera...; the
    /// profile's [synth.world]). Default: the profile's synth.variation.
    #[arg(long, value_parser = ["plain", "world"])]
    variation: Option<String>,
    /// Render only the first METRES of the pipe.
    #[arg(long)]
    max_length: Option<f64>,
    /// Frames per second (default: the profile's).
    #[arg(long)]
    fps: Option<f64>,
    /// Write a defect detector's training set of N images instead of a run: each image
    /// its own pipe with random defects, a YOLO label file per image (images/, labels/,
    /// classes.txt, boxes.csv). --look forces the wall family.
    #[arg(long, value_name = "N")]
    defect_images: Option<u64>,
}

#[derive(clap::Args)]
struct SurveyArgs {
    /// Run without the terminal UI (progress on stderr, log to file).
    #[arg(long)]
    headless: bool,
    /// Pipe profile (TOML).
    #[arg(long)]
    profile: PathBuf,
    /// Trained model (from `pipescout train`): manhole classifier and joint keypoints.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Frame source: a recorded run directory, a video file, or camera:N. Again for
    /// more (headless): the runs are surveyed at once, one log each in --log-dir.
    #[arg(long = "source", required = true)]
    sources: Vec<String>,
    /// Survey log to write (never overwritten); default: logs/<pipe>_<time>.jsonl.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Where logs go without --log: <pipe>_<time>.jsonl for one source, <run name>.jsonl
    /// (the run directory's or video's name) for each of several.
    #[arg(long, value_name = "DIR", default_value = "logs")]
    log_dir: PathBuf,
    /// Several sources: how many to survey at once (default: one per core). Each survey
    /// runs on one core.
    #[arg(long, value_name = "N")]
    jobs: Option<usize>,
    /// Joint detector (default: the profile's detection.detector).
    #[arg(long, value_enum)]
    detector: Option<DetectorArg>,
    /// Also write everything received as a recorded run into DIR.
    #[arg(long)]
    record: Option<PathBuf>,
    /// Burn the CCTV text overlay (date and time, section from → to, direction,
    /// chainage) into the frames --record writes, as inspection standards ask of survey
    /// video. Off by default: burnt-in text changes what a replay of the recording sees.
    #[arg(long, requires = "record")]
    record_overlay: bool,
    /// Headless: drive the robot of the profile's [hardware] forward at this ground
    /// speed (m/s) while surveying, frames at the recording's pace. The robot stops at
    /// the end of the source, on any error, signal or fault, and is not restarted.
    #[arg(long, value_name = "M_S", requires = "headless")]
    drive: Option<f64>,
    /// Test hook: panic@FRAME or error@FRAME (every way out must stop the robot).
    #[arg(long, hide = true)]
    inject_failure: Option<pipescout::survey::InjectedFailure>,
    /// Defect model (ONNX, YOLOv5 or YOLOv8 layout) with MODEL.classes.toml beside it;
    /// default: the shipped models/defects.onnx.
    #[arg(long, value_name = "ONNX")]
    defect_model: Option<PathBuf>,
    /// Do not look for defects.
    #[arg(long, conflicts_with = "defect_model")]
    no_defects: bool,
}

#[derive(clap::Args)]
struct TrainArgs {
    /// Pipe profile (TOML).
    #[arg(long)]
    profile: PathBuf,
    /// A recorded run with labels (again for more).
    #[arg(long = "run", required = true)]
    runs: Vec<PathBuf>,
    /// Where to write the result.
    #[arg(long)]
    out: PathBuf,
    /// Random seed (same seed, same run).
    #[arg(long, default_value_t = 7)]
    seed: u64,
}

#[derive(clap::Args)]
struct TuneArgs {
    /// Pipe profile (TOML).
    #[arg(long)]
    profile: PathBuf,
    /// Trained model (from `pipescout train`).
    #[arg(long)]
    model: Option<PathBuf>,
    /// A recorded run with labels (again for more).
    #[arg(long = "run", required = true)]
    runs: Vec<PathBuf>,
    /// Held-out run(s) for validation (never used in the search).
    #[arg(long)]
    validate: Vec<PathBuf>,
    /// Where to write the result.
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
struct BenchArgs {
    #[arg(long)]
    profile: Option<PathBuf>,
    /// A trained model, to time the default pipeline with manhole recognition; again
    /// for more (one per extractor: the whole pipeline is timed with each; one with --run).
    #[arg(long)]
    model: Vec<PathBuf>,
    /// Frames to time per stage (synthetic frames; not with --run).
    #[arg(long, default_value_t = 200)]
    frames: usize,
    /// A recorded run directory: time the real survey of it (disk reads count).
    #[arg(long)]
    run: Option<PathBuf>,
    /// Joint detector for --run (default: the profile's detection.detector).
    #[arg(long, value_enum, requires = "run")]
    detector: Option<DetectorArg>,
}

#[derive(clap::Args)]
struct DetectEvalArgs {
    /// Pipe profile (TOML).
    #[arg(long)]
    profile: PathBuf,
    /// A recorded run directory (with truth.csv or labels.csv).
    #[arg(long)]
    run: PathBuf,
    /// Trained model (from `pipescout train`).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Joint detector (default: the profile's detection.detector).
    #[arg(long, value_enum)]
    detector: Option<DetectorArg>,
    /// When the run has `boxes/` labels: also write one row per labelled frame (what was
    /// labelled, what the ring detector claimed) to this CSV.
    #[arg(long)]
    frames_csv: Option<PathBuf>,
}

#[derive(clap::Args)]
struct SimHwArgs {
    /// Profile whose [hardware] section the simulator serves (default: the demo's).
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Inject a fault: DEVICE:KIND[=ARG][@T_S] (KIND: silent, garbage, bad-crc,
    /// fault-bits=0xNNNN, over-current, slip=FACTOR, stale, stop-reply-lost; T_S
    /// seconds after start, default 0), or DEVICE:clear@T_S. Repeatable.
    #[arg(long = "fault", value_name = "SPEC")]
    faults: Vec<String>,
    /// Serve the control protocol (fault, clear, state, record, events, watchdogs) on
    /// this Unix-domain socket.
    #[arg(long, value_name = "PATH")]
    control: Option<PathBuf>,
}

#[derive(clap::Args)]
struct EvalArgs {
    /// A recorded run directory (with truth.csv or labels.csv).
    #[arg(long)]
    run: PathBuf,
    /// The survey log (JSON Lines).
    #[arg(long)]
    log: PathBuf,
    /// Profile of the pipe (default: the embedded demo).
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct RelocalizeArgs {
    /// The survey log (JSON Lines) to relocalize.
    #[arg(long)]
    log: PathBuf,
    /// The new log to write (never overwritten).
    #[arg(long)]
    out: PathBuf,
    /// Profile the survey used (default: the embedded demo).
    #[arg(long)]
    profile: Option<PathBuf>,
}

#[derive(clap::Args)]
struct ReportArgs {
    /// The survey log (JSON Lines); a `relocalize`d log gives the smoothed chainages.
    #[arg(long)]
    log: PathBuf,
    /// Profile of the pipe the survey used.
    #[arg(long)]
    profile: PathBuf,
    /// Directory to write the report's files into (made if missing).
    #[arg(long)]
    out: PathBuf,
    /// Coding standard of the observations.
    #[arg(long, value_enum, default_value = "en13508")]
    standard: StandardArg,
    /// Name of the operator, for the segment headers.
    #[arg(long)]
    operator: Option<String>,
}

#[derive(clap::Args)]
struct InspectArgs {
    /// Pipe profile (TOML).
    #[arg(long)]
    profile: PathBuf,
    /// Trained model (from `pipescout train`).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Joint detector (default: the profile's detection.detector).
    #[arg(long, value_enum)]
    detector: Option<DetectorArg>,
    /// Also write each image with what was found drawn on it, as DIR/<name>.png.
    #[arg(long, value_name = "DIR")]
    draw: Option<PathBuf>,
    /// Defect model (ONNX) with MODEL.classes.toml beside it; default: the shipped one.
    #[arg(long, value_name = "ONNX")]
    defect_model: Option<PathBuf>,
    /// Do not look for defects (no `defects` field).
    #[arg(long, conflicts_with = "defect_model")]
    no_defects: bool,
    /// Images to inspect.
    #[arg(required = true)]
    images: Vec<PathBuf>,
}

#[derive(clap::Args)]
struct DemoArgs {
    /// Run without the terminal UI.
    #[arg(long)]
    headless: bool,
    /// Where the rendered demo run goes (default: a temporary directory).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Survey log to write (never overwritten); default: logs/<pipe>_<time>.jsonl.
    #[arg(long)]
    log: Option<PathBuf>,
    /// Also store every frame as a recorded run in DIR (replayable with pictures).
    #[arg(long)]
    record: Option<PathBuf>,
    /// Burn the CCTV text overlay (date and time, section from → to, direction,
    /// chainage) into the frames --record writes. Off by default.
    #[arg(long, requires = "record")]
    record_overlay: bool,
    /// Trained model (from `pipescout train`): manhole recognition.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Console demo: run the vision flat out instead of at the profile's frame rate.
    #[arg(long)]
    full_speed: bool,
}

#[derive(clap::Args)]
struct CalibrateArgs {
    /// The photos, as a glob pattern (quote it): "shots/*.jpg".
    #[arg(long)]
    images: String,
    /// Inner corners of the board, COLSxROWS (a board of 10×7 squares is 9x6).
    #[arg(long, value_name = "COLSxROWS")]
    board: String,
    /// Side of one square, millimetres.
    #[arg(long)]
    square_mm: f64,
    /// Rewrite this profile's [camera] values with the result (comments and the rest of
    /// the file are kept).
    #[arg(long, value_name = "PROFILE")]
    write: Option<PathBuf>,
}

#[derive(clap::Args)]
struct ReplayArgs {
    /// The survey log (JSON Lines).
    log: PathBuf,
    /// The recorded run directory the log came from, for the pictures (default: the run
    /// the log's header names, when it is found).
    #[arg(long)]
    run: Option<PathBuf>,
    /// Profile of the pipe (default: the embedded demo).
    #[arg(long)]
    profile: Option<PathBuf>,
    /// Print the events as text instead of opening the console (no terminal needed).
    #[arg(long)]
    headless: bool,
    /// With --headless: print each event when its time comes, not as fast as possible.
    #[arg(long, requires = "headless")]
    pace: bool,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum DetectorArg {
    Ring,
    Keypoints,
    Hough,
}

impl From<DetectorArg> for pipescout::profile::DetectorKind {
    fn from(d: DetectorArg) -> Self {
        match d {
            DetectorArg::Ring => Self::Ring,
            DetectorArg::Keypoints => Self::Keypoints,
            DetectorArg::Hough => Self::Hough,
        }
    }
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum StandardArg {
    En13508,
    Pacp,
}

impl From<StandardArg> for pipescout::report::Standard {
    fn from(s: StandardArg) -> Self {
        match s {
            StandardArg::En13508 => Self::En13508,
            StandardArg::Pacp => Self::Pacp,
        }
    }
}

#[derive(Subcommand)]
enum ArmAction {
    /// Where the tool is for joint angles: prints {"x_mm":…,"y_mm":…,"z_mm":…} (arm base
    /// frame, docs/arm.md).
    Fk {
        #[arg(long)]
        profile: PathBuf,
        /// J1 (roll), J2, J3 in degrees.
        #[arg(long, num_args = 3, value_names = ["J1", "J2", "J3"], allow_negative_numbers = true, required = true)]
        deg: Vec<f64>,
    },
    /// Joint angles for a tool point: prints {"deg":[J1,J2,J3]} (the solution nearest the
    /// park pose), or exits non-zero with the reason (unreachable, outside a limit, too
    /// close to the pipe wall).
    Ik {
        #[arg(long)]
        profile: PathBuf,
        /// x y z of the tool in the arm base frame, mm.
        #[arg(long, num_args = 3, value_names = ["X", "Y", "Z"], allow_negative_numbers = true, required = true)]
        mm: Vec<f64>,
        /// The pipe at this chainage (its diameter); default: the survey's start.
        #[arg(long)]
        chainage: Option<f64>,
    },
}

#[derive(Subcommand)]
enum ProfileAction {
    /// Validate profiles: errors name file, line, column and key.
    Check {
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    pipescout::commands::init_tracing(cli.verbose);
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("pipescout: error: {}", pipescout::error_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// Three numbers from a `num_args = 3` option (clap has already counted them).
fn three(v: &[f64]) -> Result<[f64; 3]> {
    <[f64; 3]>::try_from(v).map_err(|_| anyhow::anyhow!("expected 3 numbers, found {}", v.len()))
}

/// Success when no file failed (profile check, inspect).
fn all_passed(failed: usize) -> ExitCode {
    if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

/// The trained model of `--model`, when given.
fn load_model(path: Option<PathBuf>) -> Result<Option<pipescout::perception::model::Model>> {
    Ok(path
        .map(|m| pipescout::perception::model::Model::load(&m))
        .transpose()?)
}

/// Hands each subcommand to its arguments' `run`.
fn run(cli: Cli) -> Result<ExitCode> {
    match cli.command {
        Command::Profile(a) => a.run(),
        Command::Arm(a) => a.run(),
        Command::Synth(a) => a.run(),
        Command::Survey(a) => a.run(),
        Command::Train(a) => a.run(),
        Command::Tune(a) => a.run(),
        Command::Bench(a) => a.run(),
        Command::DetectEval(a) => a.run(),
        Command::SimHw(a) => a.run(),
        Command::Relocalize(a) => a.run(),
        Command::Report(a) => a.run(),
        Command::Eval(a) => a.run(),
        Command::Inspect(a) => a.run(),
        Command::Demo(a) => a.run(),
        Command::Calibrate(a) => a.run(),
        Command::Replay(a) => a.run(),
    }
}

impl ProfileArgs {
    fn run(self) -> Result<ExitCode> {
        let ProfileArgs {
            action: ProfileAction::Check { files },
        } = self;
        let failed =
            cmd::profile_check::run(&files, &mut std::io::stdout(), &mut std::io::stderr());
        Ok(all_passed(failed))
    }
}

impl ArmArgs {
    fn run(self) -> Result<ExitCode> {
        let ArmArgs { action } = self;
        let value = match action {
            ArmAction::Fk { profile, deg } => {
                let profile = cmd::load_profile(Some(&profile))?;
                cmd::arm::fk(&profile, three(&deg)?)?
            }
            ArmAction::Ik {
                profile,
                mm,
                chainage,
            } => {
                let profile = cmd::load_profile(Some(&profile))?;
                cmd::arm::ik(&profile, three(&mm)?, chainage)?
            }
        };
        println!("{value}");
        Ok(ExitCode::SUCCESS)
    }
}

impl SynthArgs {
    fn run(self) -> Result<ExitCode> {
        let SynthArgs {
            profile,
            out,
            seed,
            look,
            odometry,
            variation,
            max_length,
            fps,
            defect_images,
        } = self;
        let profile = cmd::load_profile(profile.as_deref())?;
        if let Some(n) = defect_images {
            let s = pipescout::synth::dataset::write_defect_dataset(
                &profile,
                &out,
                seed,
                n,
                look.as_deref(),
            )?;
            eprintln!(
                "{}: {} images, {} defect boxes, {:.1} s",
                out.display(),
                s.images,
                s.boxes,
                s.seconds
            );
            return Ok(ExitCode::SUCCESS);
        }
        let opts = pipescout::synth::SynthOptions {
            seed,
            look,
            odometry,
            variation,
            max_length_m: max_length,
            fps,
        };
        let s = pipescout::synth::synthesize(&profile, &out, &opts)?;
        eprintln!(
            "{}: {} frames ({} look, {} joints), {:.1} MB, {:.1} s ({:.0} frames/s)",
            out.display(),
            s.frames,
            s.look,
            s.joints,
            s.bytes as f64 / 1e6,
            s.seconds,
            s.frames as f64 / s.seconds.max(1e-9)
        );
        Ok(ExitCode::SUCCESS)
    }
}

impl SurveyArgs {
    fn run(self) -> Result<ExitCode> {
        let SurveyArgs {
            headless,
            profile,
            model,
            sources,
            log,
            log_dir,
            jobs,
            detector,
            record,
            record_overlay,
            drive,
            inject_failure,
            defect_model,
            no_defects,
        } = self;
        cmd::survey::command(cmd::survey::SurveyCommand {
            headless,
            profile,
            model,
            sources,
            log,
            log_dir,
            jobs,
            detector: detector.map(Into::into),
            record,
            record_overlay,
            drive_m_s: drive,
            inject: inject_failure,
            defects: cmd::DefectModel::from_args(defect_model, no_defects),
        })
    }
}

impl TrainArgs {
    fn run(self) -> Result<ExitCode> {
        let TrainArgs {
            profile,
            runs,
            out,
            seed,
        } = self;
        let profile = cmd::load_profile(Some(&profile))?;
        let report = pipescout::train::train(&profile, &runs, seed)?;
        for m in &report.messages {
            eprintln!("{m}");
        }
        report.model.save(&out)?;
        eprintln!("model written to {}", out.display());
        Ok(ExitCode::SUCCESS)
    }
}

impl TuneArgs {
    fn run(self) -> Result<ExitCode> {
        let TuneArgs {
            profile,
            model,
            runs,
            validate,
            out,
        } = self;
        let profile = cmd::load_profile(Some(&profile))?;
        let model = load_model(model)?;
        let r = pipescout::tune::tune(&profile, model.as_ref(), &runs, &validate)?;
        eprintln!(
            "cached perception in {:.1} s; searched {} candidates in {:.1} s; best {:?}",
            r.cache_seconds, r.candidates, r.search_seconds, r.best
        );
        match r.lead {
            Some(l) => eprintln!(
                "manhole classifier's window rose {:.2} ± {:.2} m before the manholes ({} rises): detection.manhole.lead_m, lead_sd_m",
                l.mean_m, l.sd_m, l.rises
            ),
            None => eprintln!("too few manhole rises on the runs (no classifier?): the profile's lead_m, lead_sd_m kept"),
        }
        for (cause, key) in [
            (LookCause::IntoChamber, "ring_look_into_chamber"),
            (LookCause::Joint, "ring_look_joint"),
            (LookCause::FromChamber, "ring_look_from_chamber"),
        ] {
            match r.looks.get(&cause) {
                Some(l) => eprintln!("rings' look ({cause:?}): ln(inside/outside) {:.2} ± {:.2} over {} rings: estimator.{key}", l.mean, l.sd, l.rings),
                None => eprintln!("fewer than {} rings of {cause:?} on the runs: the profile's estimator.{key} kept", pipescout::tune::looks::MIN_RINGS),
            }
        }
        match &r.odometry {
            Some(m) => eprintln!(
                "odometry: scale {} per run{}, noise {:.4} of a step, {} slips in {:.1} m turned ({:.3} a metre, {} m each): estimator.odometry_noise_frac, slips_per_m, slip_length_m{}",
                m.scales.iter().map(|s| format!("{s:.3}")).collect::<Vec<_>>().join(" / "),
                m.scale_sd.map_or(String::new(), |sd| format!(" (spread {sd:.3})")),
                m.noise_frac,
                m.slips,
                m.turned_m,
                m.slips_per_m,
                m.slip_length_m.map_or("–".into(), |l| format!("{l:.2}")),
                if m.scale_sd.is_some() { ", odometry_scale_sd" } else { "" },
            ),
            None => eprintln!("too few frames with odometry on the runs: the profile's odometry model kept"),
        }
        for (name, e) in r
            .training
            .iter()
            .map(|t| ("train", t))
            .chain(r.validation.iter().map(|v| ("validate", v)))
        {
            eprintln!("  {name} {}: MAE {:.2} m ({:.2} L), within L {:.1} %, joint F1 {:.2}, manholes {}/{} missed {}", e.0, e.1.mae_m, e.1.mae_over_l, e.1.within_l_pct, e.1.f1, e.1.manholes_recognised, e.1.manholes_passed, e.1.manholes_missed.len());
        }
        if out.exists() {
            anyhow::bail!("{}: exists; tune never overwrites a profile", out.display());
        }
        std::fs::write(
            &out,
            format!(
                "# Tuned by `pipescout tune` from {} run(s).
{}",
                runs.len(),
                r.profile.to_toml_string()
            ),
        )?;
        eprintln!("tuned profile written to {}", out.display());
        Ok(ExitCode::SUCCESS)
    }
}

impl BenchArgs {
    fn run(self) -> Result<ExitCode> {
        let BenchArgs {
            profile: profile_path,
            model,
            frames,
            run,
            detector,
        } = self;
        let profile = cmd::load_profile(profile_path.as_deref())?;
        let models = model
            .iter()
            .map(|m| pipescout::perception::model::Model::load(m))
            .collect::<Result<Vec<_>, _>>()?;
        let Some(run) = run else {
            print!("{}", pipescout::bench::run(&profile, &models, frames)?);
            return Ok(ExitCode::SUCCESS);
        };
        if models.len() > 1 {
            anyhow::bail!("bench --run times one survey: give at most one --model");
        }
        let report = pipescout::bench::run_recorded(&pipescout::bench::RecordedBench {
            profile: &profile,
            profile_path: profile_path.as_deref(),
            model: models.first().zip(model.first().map(PathBuf::as_path)),
            detector: detector.map(Into::into),
            run: &run,
            survey_exe: Some(std::env::current_exe()?),
        })?;
        print!("{report}");
        Ok(ExitCode::SUCCESS)
    }
}

impl DetectEvalArgs {
    fn run(self) -> Result<ExitCode> {
        let DetectEvalArgs {
            profile,
            run,
            model,
            detector,
            frames_csv,
        } = self;
        let profile = cmd::load_profile(Some(&profile))?;
        let model = load_model(model)?;
        let det = detector
            .map(Into::into)
            .unwrap_or(profile.detection.detector);
        cmd::detect_eval::run(
            &profile,
            model.as_ref(),
            det,
            &run,
            frames_csv.as_deref(),
            &mut std::io::stdout(),
        )?;
        Ok(ExitCode::SUCCESS)
    }
}

impl SimHwArgs {
    fn run(self) -> Result<ExitCode> {
        let SimHwArgs {
            profile,
            faults,
            control,
        } = self;
        use pipescout::hw::sim_control as sc;
        let profile = cmd::load_profile(profile.as_deref())?;
        let devices = pipescout::hw::SimHandle::new(&profile.hardware, 1).device_names();
        let mut opts = sc::SimHwOptions {
            faults: Vec::new(),
            control,
        };
        for spec in &faults {
            match sc::parse_fault_spec(spec, &devices) {
                Ok(f) => opts.faults.push(f),
                Err(e) => {
                    eprintln!("pipescout: error: --fault: {e}");
                    return Ok(ExitCode::from(2));
                }
            }
        }
        sc::run_sim_hw_with(&profile, &opts)?;
        Ok(ExitCode::SUCCESS)
    }
}

impl RelocalizeArgs {
    fn run(self) -> Result<ExitCode> {
        let RelocalizeArgs { log, out, profile } = self;
        let profile = pipescout::commands::load_profile(profile.as_deref())?;
        let r = pipescout::commands::relocalize::relocalize(&profile, &log, &out)?;
        println!(
            "{}: {} poses smoothed, moved {:.3} m on average, at most {:.3} m",
            out.display(),
            r.frames,
            r.mean_shift_m,
            r.max_shift_m
        );
        Ok(ExitCode::SUCCESS)
    }
}

impl ReportArgs {
    fn run(self) -> Result<ExitCode> {
        let ReportArgs {
            log,
            profile,
            out,
            standard,
            operator,
        } = self;
        let profile = cmd::load_profile(Some(&profile))?;
        let args = cmd::report::ReportArgs {
            log,
            out,
            standard: standard.into(),
            operator,
        };
        let w = cmd::report::run(&profile, &args)?;
        println!(
            "{}: {} segments, {} observations; chainages: {}",
            args.out.display(),
            w.segments,
            w.observations,
            w.chainages
        );
        for f in &w.files {
            println!("  {}", f.display());
        }
        Ok(ExitCode::SUCCESS)
    }
}

impl EvalArgs {
    fn run(self) -> Result<ExitCode> {
        let EvalArgs {
            run,
            log,
            profile,
            json,
        } = self;
        let profile = cmd::load_profile(profile.as_deref())?;
        let r = pipescout::eval::evaluate(&profile, &run, &log)?;
        if json {
            println!("{}", serde_json::to_string_pretty(&r)?);
        } else {
            print!("{}", r.table(&run.display().to_string()));
        }
        Ok(ExitCode::SUCCESS)
    }
}

impl InspectArgs {
    fn run(self) -> Result<ExitCode> {
        let InspectArgs {
            profile,
            model,
            detector,
            draw,
            defect_model,
            no_defects,
            images,
        } = self;
        let profile = cmd::load_profile(Some(&profile))?;
        let mut defects = cmd::DefectModel::from_args(defect_model, no_defects).load()?;
        let model = load_model(model)?;
        let detector = detector
            .map(Into::into)
            .unwrap_or(profile.detection.detector);
        let failed = cmd::inspect::run(
            &profile,
            model.as_ref(),
            detector,
            defects.as_mut(),
            &images,
            draw.as_deref(),
            &mut std::io::stdout(),
        )?;
        Ok(all_passed(failed))
    }
}

impl DemoArgs {
    fn run(self) -> Result<ExitCode> {
        let DemoArgs {
            headless,
            run_dir,
            log,
            record,
            record_overlay,
            model,
            full_speed,
        } = self;
        cmd::demo::command(cmd::demo::DemoCommand {
            headless,
            run_dir,
            log,
            record,
            record_overlay,
            model,
            full_speed,
        })?;
        Ok(ExitCode::SUCCESS)
    }
}

impl CalibrateArgs {
    fn run(self) -> Result<ExitCode> {
        let CalibrateArgs {
            images,
            board,
            square_mm,
            write,
        } = self;
        let args = cmd::calibrate::CalibrateArgs {
            images,
            board,
            square_mm,
            write,
        };
        cmd::calibrate::run(&args, &mut std::io::stdout())?;
        Ok(ExitCode::SUCCESS)
    }
}

impl ReplayArgs {
    fn run(self) -> Result<ExitCode> {
        let ReplayArgs {
            log,
            run,
            profile,
            headless,
            pace,
        } = self;
        if headless || !pipescout::tui::runner::have_terminal() {
            cmd::replay_headless::run(&log, run.as_deref(), pace, &mut std::io::stdout())?;
            return Ok(ExitCode::SUCCESS);
        }
        let profile = cmd::load_profile(profile.as_deref())?;
        let run = run.or_else(|| {
            pipescout::surveylog::read_log(&log)
                .ok()
                .and_then(|c| cmd::replay_headless::run_named_by(&c.records, &log))
        });
        let keys = profile.keys.with_user_config()?;
        pipescout::tui::replay::run_replay(&log, run.as_deref(), &profile, keys)?;
        Ok(ExitCode::SUCCESS)
    }
}
