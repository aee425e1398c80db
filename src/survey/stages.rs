//! Where a survey's time goes, stage by stage, as the real path measures it: the session
//! times the source and the hand-over to the log, the pipeline its estimator, the perceiver
//! its own stages. A handful of clock reads a frame, so it is always kept; `pipescout bench
//! --run` reports it. A recorded run's source splits its own time into disk read and decode
//! ([`crate::source::RunDirSource::times`]).

use crate::perception::PerceptionTimes;
use std::time::Duration;

/// Time summed over a survey's frames, on the survey's own thread.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageTimes {
    /// The source's `next_frame`: for a recorded run, reading the file and decoding it.
    pub source: Duration,
    pub perception: PerceptionTimes,
    /// Windowing, the estimator and the frame's log records.
    pub estimator: Duration,
    /// Handing the records to the log's writer thread (the writing is on that thread).
    pub log_queue: Duration,
}
