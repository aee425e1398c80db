//! The report as CSV: one plain table of every observation (`observations.csv`, either
//! standard), and PACP's tables as a folder of per-table CSVs with NASSCO's field names
//! (`Inspections`, `Conditions`, `Media_Conditions`), the form contractors deliver when no
//! database template is supplied. Metric throughout (`IsImperial` = 0): metres and mm.

use super::model::{ObservationSource, Report, Standard, SurveyDirection};

/// A CSV table as text (the csv crate quotes what needs quoting).
fn table<const N: usize>(header: [&str; N], rows: Vec<[String; N]>) -> Result<String, String> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let err = |e: csv::Error| format!("writing CSV: {e}");
    w.write_record(header).map_err(err)?;
    for r in rows {
        w.write_record(&r).map_err(err)?;
    }
    let bytes = w.into_inner().map_err(|e| format!("writing CSV: {e}"))?;
    String::from_utf8(bytes).map_err(|e| format!("writing CSV: {e}"))
}

fn opt<T: ToString>(v: Option<T>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

/// Every observation of every segment, one row each.
pub fn write_observations_csv(r: &Report) -> Result<String, String> {
    let mut rows = Vec::new();
    for s in &r.segments {
        for o in &s.observations {
            let (source, confidence) = match &o.source {
                ObservationSource::Node => ("node".to_string(), String::new()),
                ObservationSource::Operator => ("operator".to_string(), String::new()),
                ObservationSource::Detector { class, confidence } => {
                    (format!("detector:{class}"), format!("{confidence:.2}"))
                }
            };
            rows.push([
                s.header.id.clone(),
                format!("{:.2}", o.distance_m),
                format!("{:.3}", o.chainage_m),
                o.code.clone(),
                o.name.clone(),
                opt(o.characterisation1.clone()),
                opt(o.characterisation2.clone()),
                opt(o.clock_from),
                opt(o.clock_to),
                if o.at_joint { "1" } else { "0" }.to_string(),
                opt(o.continuous.map(|c| c.code())),
                opt(o.intrusion_pct),
                opt(o.range_m.map(|x| format!("{x:.2}"))),
                opt(o.remark.clone()),
                opt(o.snapshot.clone()),
                o.video_hms(),
                source,
                confidence,
            ]);
        }
    }
    table(
        [
            "segment",
            "distance_m",
            "chainage_m",
            "code",
            "name",
            "characterisation1",
            "characterisation2",
            "clock_from",
            "clock_to",
            "at_joint",
            "continuous",
            "intrusion_pct",
            "range_m",
            "remark",
            "snapshot",
            "video_time",
            "source",
            "confidence",
        ],
        rows,
    )
}

/// PACP's tables: (file name, CSV text) for each. `Err` for an EN 13508-2 report.
pub fn write_pacp_tables(r: &Report) -> Result<Vec<(&'static str, String)>, String> {
    if r.standard != Standard::Pacp {
        return Err(
            "the PACP tables carry PACP codes; make the report with --standard pacp".into(),
        );
    }
    let mut inspections = Vec::new();
    let mut conditions = Vec::new();
    let mut media = Vec::new();
    for (i, s) in r.segments.iter().enumerate() {
        let h = &s.header;
        let inspection_id = (i + 1).to_string();
        let direction = match h.direction {
            Some(SurveyDirection::Upstream) => "U",
            Some(SurveyDirection::Downstream) => "D",
            None => "",
        };
        inspections.push([
            inspection_id.clone(),
            opt(h.operator.clone()),
            h.id.clone(),
            h.upstream_manhole.clone(),
            h.downstream_manhole.clone(),
            direction.to_string(),
            h.date.clone(),
            h.time.clone(),
            format!("{:.0}", h.diameter_mm),
            format!("{:.0}", h.diameter_mm),
            opt(h.material.clone()),
            opt(h.joint_length_m.map(|l| format!("{l:.2}"))),
            format!("{:.2}", h.length_m),
            format!("{:.2}", h.length_surveyed_m),
            "0".to_string(),
            format!("profile {}", h.profile),
        ]);
        for o in &s.observations {
            let condition_id = (conditions.len() + 1).to_string();
            conditions.push([
                condition_id.clone(),
                inspection_id.clone(),
                format!("{:.2}", o.distance_m),
                o.code.clone(),
                opt(o.continuous.map(|c| c.code())),
                opt(o.intrusion_pct),
                if o.at_joint { "Y" } else { "" }.to_string(),
                opt(o.clock_from),
                opt(o.clock_to),
                opt(o.remark.clone()),
                o.video_hms(),
            ]);
            if let Some(file) = &o.snapshot {
                media.push([condition_id, inspection_id.clone(), file.clone()]);
            }
        }
    }
    Ok(vec![
        (
            "Inspections.csv",
            table(
                [
                    "InspectionID",
                    "Surveyed_By",
                    "Pipe_Segment_Reference",
                    "Upstream_MH",
                    "Downstream_MH",
                    "Direction",
                    "Inspection_Date",
                    "Inspection_Time",
                    "Height",
                    "Width",
                    "Material",
                    "Pipe_Joint_Length",
                    "Total_Length",
                    "Length_Surveyed",
                    "IsImperial",
                    "Additional_Info",
                ],
                inspections,
            )?,
        ),
        (
            "Conditions.csv",
            table(
                [
                    "ConditionID",
                    "InspectionID",
                    "Distance",
                    "PACP_Code",
                    "Continuous",
                    "Value_Percent",
                    "Joint",
                    "Clock_At_From",
                    "Clock_To",
                    "Remarks",
                    "VCR_Time",
                ],
                conditions,
            )?,
        ),
        (
            "Media_Conditions.csv",
            table(["ConditionID", "InspectionID", "File_Name"], media)?,
        ),
    ])
}
