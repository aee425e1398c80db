//! Each export of `pipescout report`, made from the fixed fixture log
//! (tests/fixtures/report/survey.jsonl) and the demo profile, checked by a parser nobody here
//! wrote where one exists. A check whose tool is missing prints `SKIP (not run)` and returns;
//! under CI (CI=true), where install.sh installs every tool, a missing tool fails instead.

use pipescout::commands::report::{run, ReportArgs};
use pipescout::profile::Profile;
use pipescout::report::Standard;
use pipescout::survey::codes::CodeTable;
use std::path::{Path, PathBuf};
use std::process::Command;

const DIR: &str = env!("CARGO_MANIFEST_DIR");

fn fixture_log() -> PathBuf {
    Path::new(DIR).join("tests/fixtures/report/survey.jsonl")
}

/// The report of the fixture log in `standard`, written into a fresh directory.
fn make_report(standard: Standard) -> tempfile::TempDir {
    let out = tempfile::tempdir().unwrap();
    let args = ReportArgs {
        log: fixture_log(),
        out: out.path().to_path_buf(),
        standard,
        operator: Some("A. Crew".into()),
    };
    run(&Profile::demo(), &args).unwrap();
    out
}

/// A check's tool is missing: fail under CI (install.sh installs it), else say it did not run.
fn tool_missing(what: &str) {
    if std::env::var_os("CI").is_some() {
        panic!("{what} is missing under CI: install.sh should have installed it");
    }
    eprintln!("SKIP (not run): {what} is missing; run install.sh");
}

/// Validate `files` against the vendored ISYBAU 2013 XSD with Python's xmlschema, or with
/// xmllint when xmlschema is absent. None when neither is installed.
fn validate_isybau(files: &[&Path]) -> Option<(bool, String)> {
    let xsd =
        Path::new(DIR).join("tests/fixtures/isybau-2013/1302_ISYBAU_XML_Schema/1302-metadaten.xsd");
    let py = Command::new("python3")
        .arg(Path::new(DIR).join("tests/peers/isybau_validate.py"))
        .arg(&xsd)
        .args(files)
        .output();
    let out = match py {
        Ok(o) if o.status.code() != Some(3) => o,
        _ => Command::new("xmllint")
            .arg("--noout")
            .arg("--schema")
            .arg(&xsd)
            .args(files)
            .output()
            .ok()?,
    };
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    Some((out.status.success(), text))
}

#[test]
fn isybau_xml_validates_against_the_official_xsd_as_the_official_sample_does() {
    let out = make_report(Standard::En13508);
    let ours = out.path().join("isybau.xml");
    let sample = Path::new(DIR).join(
        "tests/fixtures/isybau-2013/1302_ISYBAU_XML_Beispieldaten/\
         ISYBAU_XML-2013-Zustandsdaten_DIN_EN_13508-2_AH_Abwasser.xml",
    );
    // The control first, alone: a validator that rejects the official sample proves nothing.
    let Some((ok, text)) = validate_isybau(&[&sample]) else {
        return tool_missing("python3 with xmlschema, and xmllint");
    };
    assert!(ok, "the official sample does not validate: {text}");
    let (ok, text) = validate_isybau(&[&ours]).unwrap();
    assert!(ok, "{}: {text}", ours.display());
    // And a broken document is rejected (the validator really looks).
    let broken = out.path().join("broken.xml");
    let xml = std::fs::read_to_string(&ours).unwrap();
    std::fs::write(
        &broken,
        xml.replacen("<Station>0.00</Station>", "<Station>zero</Station>", 1),
    )
    .unwrap();
    let (ok, text) = validate_isybau(&[&broken]).unwrap();
    assert!(!ok, "a Station of `zero` validated: {text}");
}

/// The text of every `<name>` element in `xml`, read with quick-xml's reader.
fn element_texts(xml: &str, name: &str) -> Vec<String> {
    use quick_xml::events::Event;
    let mut reader = quick_xml::Reader::from_str(xml);
    let (mut inside, mut found) = (false, Vec::new());
    loop {
        match reader.read_event().unwrap() {
            Event::Start(e) => inside = e.local_name().as_ref() == name,
            Event::Text(t) if inside => found.push(t.into_inner().into_owned()),
            Event::End(_) => inside = false,
            Event::Eof => break,
            _ => {}
        }
    }
    found
}

#[test]
fn isybau_observation_codes_are_all_in_the_en13508_table() {
    let out = make_report(Standard::En13508);
    let xml = std::fs::read_to_string(out.path().join("isybau.xml")).unwrap();
    let codes = element_texts(&xml, "InspektionsKode");
    assert_eq!(
        codes,
        ["BCD", "BBA", "BAB", "BAB", "BDB", "BCE", "BCD", "BBC", "BAG", "BCE"]
    );
    let table = CodeTable::en13508_2();
    for c in &codes {
        table.lookup(c).unwrap_or_else(|e| panic!("{c}: {e}"));
    }
    assert_eq!(element_texts(&xml, "Station")[1], "7.30");
    assert_eq!(element_texts(&xml, "Streckenschaden"), ["A", "B"]);
}

/// The report model of the fixture log, for comparing an export read back with it.
fn model(standard: Standard) -> pipescout::report::Report {
    let log = pipescout::surveylog::read_log(&fixture_log()).unwrap();
    let opts = pipescout::report::ReportOptions {
        standard,
        operator: Some("A. Crew".into()),
        log_name: "survey.jsonl".into(),
    };
    pipescout::report::build_report(&log.records, &Profile::demo(), &opts).unwrap()
}

#[test]
fn en13508_text_reads_back_with_an_independent_reader() {
    let out = make_report(Standard::En13508);
    let text = out.path().join("en13508-2.txt");
    let res = Command::new("python3")
        .arg(Path::new(DIR).join("tests/peers/en13508_read.py"))
        .arg(&text)
        .output();
    let Ok(res) = res else {
        return tool_missing("python3");
    };
    assert!(
        res.status.success(),
        "{}",
        String::from_utf8_lossy(&res.stderr)
    );
    let read: serde_json::Value = serde_json::from_slice(&res.stdout).unwrap();
    assert_eq!(read["header"]["separator"], ",");
    let r = model(Standard::En13508);
    let sections = read["sections"].as_array().unwrap();
    assert_eq!(sections.len(), r.segments.len());
    for (sec, seg) in sections.iter().zip(&r.segments) {
        let h = &seg.header;
        assert_eq!(sec["header"]["AAA"], h.id.as_str());
        assert_eq!(sec["header"]["AAB"], h.start_node.as_str());
        assert_eq!(sec["header"]["AAD"], h.upstream_manhole.as_str());
        assert_eq!(sec["header"]["AAF"], h.downstream_manhole.as_str());
        assert_eq!(sec["header"]["AAK"], "A");
        assert_eq!(sec["header"]["ABH"], "A. Crew");
        let obs = sec["observations"].as_array().unwrap();
        assert_eq!(obs.len(), seg.observations.len());
        for (o, m) in obs.iter().zip(&seg.observations) {
            assert!((o["position"].as_f64().unwrap() - m.distance_m).abs() < 0.005);
            assert_eq!(o["code"], m.code.as_str());
            let clock = m.clock_from.map(|c| c.to_string()).unwrap_or_default();
            assert_eq!(o["clock1"], clock.as_str());
            assert_eq!(o["joint"], if m.at_joint { "A" } else { "" });
            let cont = m.continuous.map(|c| c.code()).unwrap_or_default();
            assert_eq!(o["continuous"], cont.as_str());
            assert_eq!(o["video"], m.video_hms().as_str());
            assert_eq!(o["photo"], m.snapshot.clone().unwrap_or_default().as_str());
        }
    }
    // The reader refuses what is not the format (it really parses).
    let bad = out.path().join("bad.txt");
    let broken = std::fs::read_to_string(&text)
        .unwrap()
        .replace(",BBA,", ",XYZ,");
    std::fs::write(&bad, broken).unwrap();
    let res = Command::new("python3")
        .arg(Path::new(DIR).join("tests/peers/en13508_read.py"))
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!res.status.success());
    assert!(String::from_utf8_lossy(&res.stderr).contains("'XYZ' is not an EN 13508-2 main code"));
}

/// Rows of a CSV text, as maps from column name to value.
fn csv_rows(text: &str) -> Vec<std::collections::HashMap<String, String>> {
    let mut r = csv::Reader::from_reader(text.as_bytes());
    let header = r.headers().unwrap().clone();
    r.records()
        .map(|rec| {
            let rec = rec.unwrap();
            header
                .iter()
                .zip(rec.iter())
                .map(|(h, v)| (h.to_string(), v.to_string()))
                .collect()
        })
        .collect()
}

#[test]
fn pacp_tables_carry_nassco_fields_and_pacp_codes() {
    let out = make_report(Standard::Pacp);
    let dir = out.path().join("pacp");
    let inspections = csv_rows(&std::fs::read_to_string(dir.join("Inspections.csv")).unwrap());
    assert_eq!(inspections.len(), 2);
    assert_eq!(inspections[0]["Upstream_MH"], "MH1");
    assert_eq!(inspections[0]["Direction"], "D");
    assert_eq!(inspections[1]["Length_Surveyed"], "20.00");
    let conditions = csv_rows(&std::fs::read_to_string(dir.join("Conditions.csv")).unwrap());
    let codes: Vec<&str> = conditions.iter().map(|c| c["PACP_Code"].as_str()).collect();
    assert_eq!(
        codes,
        ["AMH", "RMB", "CM", "CM", "MGO", "AMH", "AMH", "DSZ", "TFI", "AMH"]
    );
    let table = CodeTable::pacp();
    for c in &codes {
        table.lookup(c).unwrap_or_else(|e| panic!("{c}: {e}"));
    }
    assert_eq!(conditions[2]["Continuous"], "S01");
    assert_eq!(conditions[7]["Joint"], "Y");
    assert_eq!(conditions[8]["Value_Percent"], "20");
    let media = csv_rows(&std::fs::read_to_string(dir.join("Media_Conditions.csv")).unwrap());
    assert_eq!(media.len(), 1);
    assert_eq!(media[0]["ConditionID"], "2");
    // An EN 13508-2 report writes no PACP tables.
    assert!(!make_report(Standard::En13508).path().join("pacp").exists());
}

#[test]
fn the_observation_csv_has_one_row_per_observation() {
    let out = make_report(Standard::En13508);
    let rows = csv_rows(&std::fs::read_to_string(out.path().join("observations.csv")).unwrap());
    let r = model(Standard::En13508);
    let n: usize = r.segments.iter().map(|s| s.observations.len()).sum();
    assert_eq!(rows.len(), n);
    assert_eq!(rows[1]["code"], "BBA");
    assert_eq!(rows[1]["source"], "detector:roots");
    assert_eq!(rows[4]["remark"], "water level about 10 %");
}

/// `(kind, WKT)` of every feature, as GDAL (what QGIS reads GeoJSON with) reads the file.
fn gdal_features(path: &Path) -> Option<Vec<(String, String, String)>> {
    let out = Command::new("ogr2ogr")
        .args(["-f", "CSV", "/vsistdout/"])
        .arg(path)
        .args(["-lco", "GEOMETRY=AS_WKT"])
        .output()
        .ok()?;
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows = csv_rows(&String::from_utf8(out.stdout).unwrap());
    Some(
        rows.into_iter()
            .map(|r| {
                let id = r.get("id").cloned().unwrap_or_default() + &r["code"];
                (r["kind"].clone(), id, r["WKT"].clone())
            })
            .collect(),
    )
}

#[test]
fn geojson_opens_in_gdal_with_the_profile_geometry() {
    let out = make_report(Standard::En13508);
    let path = out.path().join("report.geojson");
    // A real GeoJSON parser (not ours) reads it first; then GDAL, as QGIS does.
    let text = std::fs::read_to_string(&path).unwrap();
    let parsed: geojson::GeoJson = text.parse().unwrap();
    let geojson::GeoJson::FeatureCollection(fc) = parsed else {
        panic!("not a FeatureCollection");
    };
    assert_eq!(fc.features.len(), 3 + 2 + 10);
    let Some(features) = gdal_features(&path) else {
        return tool_missing("ogr2ogr (gdal-bin)");
    };
    let profile = Profile::demo();
    for m in &profile.manholes {
        let wkt = format!("POINT ({} {})", m.easting.unwrap(), m.northing.unwrap());
        assert!(
            features
                .iter()
                .any(|(k, id, w)| k == "manhole" && id == &m.id && w == &wkt),
            "{} at {wkt} not in {features:?}",
            m.id
        );
    }
    let lines: Vec<&String> = features
        .iter()
        .filter(|(k, _, _)| k == "segment")
        .map(|(_, _, w)| w)
        .collect();
    assert_eq!(
        lines,
        [
            "LINESTRING (435120 387310,435139 387316)",
            "LINESTRING (435139 387316,435158 387322)"
        ]
    );
    // The roots at 7.3 m lie 7.3/20 of the way from MH1 to MH2.
    let roots = features.iter().find(|(_, id, _)| id == "BBA").unwrap();
    let f = 7.3 / 20.0;
    let (x, y) = (435120.0 + f * 19.0, 387310.0 + f * 6.0);
    let xy: Vec<f64> = roots.2["POINT (".len()..roots.2.len() - 1]
        .split(' ')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(
        (xy[0] - x).abs() < 1e-6 && (xy[1] - y).abs() < 1e-6,
        "{roots:?}"
    );
    // GDAL takes the profile's coordinate system from the file.
    let info = Command::new("ogrinfo")
        .args(["-al", "-so"])
        .arg(&path)
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&info.stdout).contains("British National Grid"));
}
