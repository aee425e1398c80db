//! `--record DIR`: write what a survey received as a recorded run (CONTRACT section 1), so
//! any live survey replays exactly. Frames that arrived encoded are stored byte for byte;
//! decoded-only frames (cameras) are stored as lossless PNG.

use super::Frame;

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

pub struct RunRecorder {
    dir: PathBuf,
    run_csv: File,
}

impl RunRecorder {
    pub fn create(dir: &Path) -> std::io::Result<RunRecorder> {
        if dir.join("run.csv").exists() {
            return Err(std::io::Error::new(
                std::io::ErrorKind::AlreadyExists,
                format!(
                    "{}: already holds a recorded run; recordings are never overwritten",
                    dir.display()
                ),
            ));
        }
        std::fs::create_dir_all(dir.join("frames"))?;
        let mut run_csv = File::create(dir.join("run.csv"))?;
        run_csv.write_all(b"frame,t_s,odometry_m\n")?;
        Ok(RunRecorder {
            dir: dir.to_path_buf(),
            run_csv,
        })
    }

    pub fn record(&mut self, frame: &Frame) -> std::io::Result<()> {
        let stem = format!("{:06}", frame.index);
        match (&frame.encoded, &frame.image) {
            (Some((bytes, ext)), _) => {
                std::fs::write(self.dir.join("frames").join(format!("{stem}.{ext}")), bytes)?;
            }
            (None, Some(img)) => {
                let mut buf = opencv::core::Vector::<u8>::new();
                opencv::imgcodecs::imencode(".png", img, &mut buf, &opencv::core::Vector::new())
                    .map_err(std::io::Error::other)?;
                std::fs::write(
                    self.dir.join("frames").join(format!("{stem}.png")),
                    buf.as_slice(),
                )?;
            }
            // Nothing was received for this frame: keep the row, store an empty file, which
            // the reader reports and skips the same way on replay.
            (None, None) => {
                std::fs::write(self.dir.join("frames").join(format!("{stem}.png")), b"")?
            }
        }
        let odo = frame.odometry_m.map(|o| format!("{o}")).unwrap_or_default();
        writeln!(self.run_csv, "{},{},{}", frame.index, frame.t_s, odo)?;
        Ok(())
    }
}
