//! A survey's `defect` lines scored against a synthetic run's `truth_defects.csv`.
//!
//! Matching rule: each logged defect (in log order) takes the nearest true defect of the
//! same class within L of its chainage that no earlier line took; one-to-one. A true
//! defect the camera never saw (`visible_px` 0: under the water line, behind debris; see
//! `synth`'s defect sight) is not counted as missed, and a line that takes one is not
//! spurious either (it is counted apart). Runs whose truth has no `visible_px` column count
//! every true defect as seen.

use serde::Serialize;
use std::path::Path;

/// One row of `truth_defects.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct TrueDefect {
    pub class: String,
    pub chainage_m: f64,
    /// The most pixels it changed in a frame the run checked; None when not recorded.
    pub visible_px: Option<usize>,
}

impl TrueDefect {
    fn seen(&self) -> bool {
        self.visible_px != Some(0)
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DefectScore {
    /// True defects the camera could see, and those it never could.
    pub true_seen: usize,
    pub true_hidden: usize,
    /// Seen true defects matched by a logged line.
    pub found: usize,
    /// Logged lines that matched a hidden true defect.
    pub hidden_found: usize,
    /// Seen true defects no line matched, as "class at chainage m".
    pub missed: Vec<String>,
    /// Logged lines that matched no true defect, as "class at chainage m".
    pub spurious: Vec<String>,
}

impl DefectScore {
    /// found / seen (1 when nothing could be seen).
    pub fn recall(&self) -> f64 {
        if self.true_seen == 0 {
            1.0
        } else {
            self.found as f64 / self.true_seen as f64
        }
    }
}

/// `truth_defects.csv` of a run; None when the run has none (a recorded run).
pub fn read_true_defects(path: &Path) -> anyhow::Result<Option<Vec<TrueDefect>>> {
    if !path.exists() {
        return Ok(None);
    }
    let mut rdr = csv::Reader::from_path(path)
        .map_err(|e| anyhow::anyhow!("{}: cannot read: {e}", path.display()))?;
    let headers = rdr
        .headers()
        .map_err(|e| anyhow::anyhow!("{}:1: {e}", path.display()))?
        .clone();
    let column = |name: &str| headers.iter().position(|h| h.trim() == name);
    let (Some(class_col), Some(chainage_col)) = (column("class"), column("chainage_m")) else {
        anyhow::bail!("{}:1: needs columns class and chainage_m", path.display());
    };
    let visible_col = column("visible_px");
    let mut out = Vec::new();
    for (i, row) in rdr.records().enumerate() {
        let line = i + 2;
        let row = row.map_err(|e| anyhow::anyhow!("{}:{line}: {e}", path.display()))?;
        let field = |c: usize| row.get(c).map(str::trim).unwrap_or("");
        let chainage_m: f64 = field(chainage_col).parse().map_err(|_| {
            anyhow::anyhow!(
                "{}:{line}: bad chainage_m {:?}",
                path.display(),
                field(chainage_col)
            )
        })?;
        let visible_px = match visible_col {
            None => None,
            Some(c) => Some(field(c).parse().map_err(|_| {
                anyhow::anyhow!("{}:{line}: bad visible_px {:?}", path.display(), field(c))
            })?),
        };
        out.push(TrueDefect {
            class: field(class_col).to_string(),
            chainage_m,
            visible_px,
        });
    }
    Ok(Some(out))
}

/// Score logged defects (class, chainage) against the truth; `l_m` is the pipe's joint
/// spacing, the tolerance issue 14 asks for.
pub fn score(truth: &[TrueDefect], logged: &[(String, f64)], l_m: f64) -> DefectScore {
    let mut taken = vec![false; truth.len()];
    let mut s = DefectScore {
        true_seen: truth.iter().filter(|t| t.seen()).count(),
        true_hidden: truth.iter().filter(|t| !t.seen()).count(),
        ..DefectScore::default()
    };
    for (class, z) in logged {
        let nearest = truth
            .iter()
            .enumerate()
            .filter(|(i, t)| !taken[*i] && t.class == *class && (t.chainage_m - z).abs() <= l_m)
            .min_by(|a, b| {
                (a.1.chainage_m - z)
                    .abs()
                    .total_cmp(&(b.1.chainage_m - z).abs())
            });
        match nearest {
            Some((i, t)) => {
                taken[i] = true;
                if t.seen() {
                    s.found += 1;
                } else {
                    s.hidden_found += 1;
                }
            }
            None => s.spurious.push(format!("{class} at {z:.2} m")),
        }
    }
    s.missed = truth
        .iter()
        .zip(&taken)
        .filter(|(t, took)| t.seen() && !**took)
        .map(|(t, _)| format!("{} at {:.2} m", t.class, t.chainage_m))
        .collect();
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(class: &str, z: f64, px: Option<usize>) -> TrueDefect {
        TrueDefect {
            class: class.into(),
            chainage_m: z,
            visible_px: px,
        }
    }

    #[test]
    fn lines_take_the_nearest_true_defect_of_their_class_within_l_once() {
        let truth = [
            t("roots", 3.5, Some(900)),
            t("roots", 5.0, Some(900)),
            t("crack", 6.3, Some(400)),
            t("settled_deposit", 11.8, Some(0)),
        ];
        let logged = [
            ("roots".to_string(), 4.9),
            ("roots".to_string(), 5.1),
            ("crack".to_string(), 9.0),
            ("settled_deposit".to_string(), 11.5),
        ];
        let s = score(&truth, &logged, 2.0);
        assert_eq!((s.true_seen, s.true_hidden), (3, 1));
        // 4.9 takes 5.0 (nearest), 5.1 then takes 3.5 (the only one left within 2 m).
        assert_eq!(s.found, 2);
        assert_eq!(s.hidden_found, 1);
        assert_eq!(s.missed, vec!["crack at 6.30 m"]);
        assert_eq!(s.spurious, vec!["crack at 9.00 m"]);
        assert!((s.recall() - 2.0 / 3.0).abs() < 1e-12);
    }

    #[test]
    fn a_hidden_defect_not_logged_is_not_missed_and_old_truth_counts_all_as_seen() {
        let s = score(&[t("obstacle", 14.6, Some(0))], &[], 2.0);
        assert_eq!((s.true_seen, s.found, s.missed.len()), (0, 0, 0));
        assert_eq!(s.recall(), 1.0);
        let s = score(&[t("obstacle", 14.6, None)], &[], 2.0);
        assert_eq!(s.missed, vec!["obstacle at 14.60 m"]);
    }

    #[test]
    fn a_bad_row_names_its_file_and_line() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("truth_defects.csv");
        std::fs::write(
            &p,
            "class,code,chainage_m,visible_px\nroots,BBA,3.5,10\ncrack,BAB,x,4\n",
        )
        .unwrap();
        let e = read_true_defects(&p).unwrap_err().to_string();
        assert!(
            e.contains("truth_defects.csv:3") && e.contains("chainage_m"),
            "{e}"
        );
        assert_eq!(
            read_true_defects(&dir.path().join("none.csv")).unwrap(),
            None
        );
    }
}
