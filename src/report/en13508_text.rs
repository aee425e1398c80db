//! The EN 13508-2 data transfer text: a `#A` file header (character set, language, field
//! separator, decimal mark, quote, year of the standard), then per segment a `#B01=` block
//! (the header codes on one line, their values on the next), a `#C=` block (the observation
//! columns, then one row per observation) and `#Z`. EN 13508-2 reports only.
//!
//! Header codes written: AAA section, AAB start node, AAD node 1 (upstream), AAF node 2
//! (downstream), AAK direction (A downstream, B upstream), ABA standard, ABF date, ABG time,
//! ABH inspector, ABQ anticipated length, ACB height, ACC width, ACG pipe unit length.
//! Observation columns: I position, J continuous defect (S01 / F01), A code, B/C
//! characterisations, D/E quantifications (D: the node at BCD/BCE, else intrusion %), F remarks,
//! G/H clock, K joint (A = at a joint), M photo, N video time.

use super::model::{Observation, Report, SegmentReport, Standard, SurveyDirection};

const SEPARATOR: char = ',';
const HEADER_CODES: [&str; 13] = [
    "AAA", "AAB", "AAD", "AAF", "AAK", "ABA", "ABF", "ABG", "ABH", "ABQ", "ACB", "ACC", "ACG",
];
const COLUMNS: [&str; 13] = [
    "I", "J", "A", "B", "C", "D", "E", "F", "G", "H", "K", "M", "N",
];

/// A field, quoted when it holds the separator, a quote or a line break.
fn field(s: &str) -> String {
    if s.contains([SEPARATOR, '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\"").replace(['\n', '\r'], " "))
    } else {
        s.to_string()
    }
}

fn line(fields: &[String]) -> String {
    let v: Vec<String> = fields.iter().map(|f| field(f)).collect();
    v.join(&SEPARATOR.to_string())
}

/// The exchange text of `report`; `Err` for a PACP report.
pub fn write_en13508_text(report: &Report) -> Result<String, String> {
    if report.standard != Standard::En13508 {
        return Err(
            "the EN 13508-2 exchange text carries EN codes; make the report with \
                    --standard en13508"
                .into(),
        );
    }
    let mut out = String::new();
    for (k, v) in [
        ("A1", "UTF-8"),
        ("A2", "en"),
        ("A3", ","),
        ("A4", "."),
        ("A5", "\""),
        ("A6", "2011"),
    ] {
        out.push_str(&format!("#{k}={v}\n"));
    }
    for s in &report.segments {
        section(&mut out, s);
    }
    Ok(out)
}

fn section(out: &mut String, s: &SegmentReport) {
    let h = &s.header;
    let direction = match h.direction {
        Some(SurveyDirection::Upstream) => "B",
        _ => "A",
    };
    let dn = format!("{:.0}", h.diameter_mm);
    let values = [
        h.id.clone(),
        h.start_node.clone(),
        h.upstream_manhole.clone(),
        h.downstream_manhole.clone(),
        direction.to_string(),
        "EN 13508-2:2003+A1:2011".to_string(),
        h.date.clone(),
        h.time.get(..5).unwrap_or(&h.time).to_string(),
        h.operator.clone().unwrap_or_default(),
        format!("{:.2}", h.length_m),
        dn.clone(),
        dn,
        h.joint_length_m
            .map(|l| format!("{l:.2}"))
            .unwrap_or_default(),
    ];
    out.push_str(&format!("#B01={}\n", HEADER_CODES.join(",")));
    out.push_str(&line(&values));
    out.push('\n');
    out.push_str(&format!("#C={}\n", COLUMNS.join(",")));
    for o in &s.observations {
        out.push_str(&line(&row(o, s)));
        out.push('\n');
    }
    out.push_str("#Z\n");
}

fn row(o: &Observation, s: &SegmentReport) -> Vec<String> {
    let opt = |v: &Option<String>| v.clone().unwrap_or_default();
    let hour = |h: Option<u8>| h.map(|h| h.to_string()).unwrap_or_default();
    let d = match o.code.as_str() {
        "BCD" => s.header.start_node.clone(),
        "BCE" => s.header.finish_node.clone(),
        _ => o.intrusion_pct.map(|q| format!("{q}")).unwrap_or_default(),
    };
    let mut remarks: Vec<String> = o.remark.iter().cloned().collect();
    if let Some(r) = o.range_m {
        remarks.push(format!("range {r:.2} m"));
    }
    vec![
        format!("{:.2}", o.distance_m),
        o.continuous.map(|c| c.code()).unwrap_or_default(),
        o.code.clone(),
        opt(&o.characterisation1),
        opt(&o.characterisation2),
        d,
        String::new(),
        remarks.join("; "),
        hour(o.clock_from),
        hour(o.clock_to),
        if o.at_joint {
            "A".into()
        } else {
            String::new()
        },
        opt(&o.snapshot),
        o.video_hms(),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fields_with_separators_or_quotes_are_quoted() {
        assert_eq!(field("plain"), "plain");
        assert_eq!(field("a, b"), "\"a, b\"");
        assert_eq!(field("say \"hi\""), "\"say \"\"hi\"\"\"");
    }
}
