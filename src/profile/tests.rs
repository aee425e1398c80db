//! Unit tests of the profile module: the embedded and shipped profiles are valid, errors
//! point at the right place and suggest near keys, serialisation round-trips, and segment
//! lookups resolve overrides and clamp at the ends.

use super::error::{line_col, ProfileError};
use super::*;
use std::path::{Path, PathBuf};

/// A small valid profile; tests edit single lines of it.
const BASE: &str = r#"[pipe]
name = "Test pipe"
diameter_mm = 450.0
joint_spacing_m = 2.0
length_m = 40.0

[[manholes]]
id = "MH1"
chainage_m = 0.0

[[manholes]]
id = "MH2"
chainage_m = 20.0

[[manholes]]
id = "MH3"
chainage_m = 40.0

[camera]
fx = 230.0
fy = 230.0
cx = 160.0
cy = 120.0
"#;

fn with_line(old: &str, new: &str) -> String {
    assert!(BASE.contains(old), "BASE has no line {old:?}");
    BASE.replacen(old, new, 1)
}

fn parse(text: &str) -> Result<Profile, ProfileError> {
    Profile::from_toml_str(text, "test.toml")
}

/// The error's rendered lines, `test.toml:LINE:COL: message` each.
fn error_lines(text: &str) -> Vec<String> {
    match parse(text) {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(e) => e.to_string().lines().map(str::to_string).collect(),
    }
}

fn shipped_profiles() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    files
}

#[test]
fn embedded_demo_profile_is_valid() {
    let p = Profile::from_toml_str(DEMO_PROFILE_TOML, "<embedded demo profile>")
        .unwrap_or_else(|e| panic!("embedded demo profile: {e}"));
    assert_eq!(p, Profile::demo());
    assert!(p.manholes.len() >= 2, "the demo needs a segment to survey");
    assert!(p.synth.is_some(), "the demo renders its pipe from [synth]");
    assert!(p.hardware.simulated, "the demo must never touch real ports");
}

#[test]
fn embedded_demo_profile_is_the_shipped_demo_file() {
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("profiles/demo.toml");
    assert_eq!(Profile::load(&file).unwrap(), Profile::demo());
}

#[test]
fn every_shipped_profile_loads() {
    let files = shipped_profiles();
    assert!(
        files.len() >= 4,
        "expected the demo and pipes 1-3, found {files:?}"
    );
    for f in &files {
        if let Err(e) = Profile::load(f) {
            panic!("{} does not load:\n{e}", f.display());
        }
    }
}

#[test]
fn base_test_profile_is_valid_and_gets_defaults() {
    let p = parse(BASE).unwrap();
    assert_eq!(p.camera.dist, [0.0; 5]);
    assert_eq!((p.camera.width, p.camera.height), (320, 240));
    assert_eq!(p.detection, Detection::default());
    assert_eq!(p.estimator, EstimatorParams::default());
    assert!(p.synth.is_none());
    assert!(p.segments.is_empty());
}

#[test]
fn profile_with_unknown_key_suggests_the_near_match() {
    let text = with_line("joint_spacing_m = 2.0", "joint_spacng_m = 2.0");
    let lines = error_lines(&text);
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert!(lines[0].starts_with("test.toml:4:1: "), "{}", lines[0]);
    assert!(lines[0].contains("`joint_spacng_m`"), "{}", lines[0]);
    assert!(
        lines[0].ends_with("did you mean `joint_spacing_m`?"),
        "{}",
        lines[0]
    );
}

#[test]
fn unknown_section_suggests_the_near_section() {
    let lines = error_lines(&with_line("[camera]", "[camra]"));
    assert!(lines[0].starts_with("test.toml:19:2: "), "{}", lines[0]);
    assert!(lines[0].contains("did you mean `camera`?"), "{}", lines[0]);
}

#[test]
fn unknown_key_in_a_manhole_suggests_the_manhole_key() {
    let lines = error_lines(&with_line("chainage_m = 20.0", "chainage = 20.0"));
    assert!(lines[0].starts_with("test.toml:13:1: "), "{}", lines[0]);
    assert!(
        lines[0].contains("did you mean `chainage_m`?"),
        "{}",
        lines[0]
    );
}

#[test]
fn unknown_key_unlike_any_known_key_gets_no_suggestion() {
    let lines = error_lines(&with_line("length_m = 40.0", "length_m = 40.0\nzzqx = 1"));
    assert!(lines[0].starts_with("test.toml:6:1: "), "{}", lines[0]);
    assert!(lines[0].contains("unknown field `zzqx`"), "{}", lines[0]);
    assert!(!lines[0].contains("did you mean"), "{}", lines[0]);
}

#[test]
fn out_of_range_value_points_at_the_value() {
    let lines = error_lines(&with_line(
        "joint_spacing_m = 2.0",
        "joint_spacing_m = -2.5",
    ));
    assert_eq!(
        lines,
        ["test.toml:4:19: pipe.joint_spacing_m must be between 0.1 and 20, found -2.5"]
    );
}

#[test]
fn manhole_out_of_order_points_at_the_later_manhole() {
    let lines = error_lines(&with_line("chainage_m = 20.0", "chainage_m = 45.0"));
    // MH3 (chainage on line 17) is the one that comes after a larger chainage.
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert!(lines[0].starts_with("test.toml:17:14: "), "{}", lines[0]);
    assert!(lines[0].contains("chainage order"), "{}", lines[0]);
}

#[test]
fn duplicate_manhole_id_points_at_the_second_one() {
    let lines = error_lines(&with_line("id = \"MH3\"", "id = \"MH2\""));
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert!(lines[0].starts_with("test.toml:16:6: "), "{}", lines[0]);
    assert!(lines[0].contains("\"MH2\" appears twice"), "{}", lines[0]);
}

#[test]
fn every_semantic_problem_is_reported_in_one_go() {
    let text = with_line("joint_spacing_m = 2.0", "joint_spacing_m = -2.5").replacen(
        "fx = 230.0",
        "fx = 0.0",
        1,
    );
    let lines = error_lines(&text);
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert!(lines[0].starts_with("test.toml:4:19: pipe.joint_spacing_m"));
    assert!(lines[1].starts_with("test.toml:20:6: camera.fx must be greater than 0"));
}

#[test]
fn syntax_error_points_at_the_line_and_column() {
    let text = with_line("length_m = 40.0", "length_m = 40.0.0");
    let lines = error_lines(&text);
    assert!(lines[0].starts_with("test.toml:5:"), "{}", lines[0]);
}

#[test]
fn wrong_type_points_at_the_value() {
    let lines = error_lines(&with_line("diameter_mm = 450.0", "diameter_mm = \"450\""));
    assert!(lines[0].starts_with("test.toml:3:15: "), "{}", lines[0]);
    assert!(lines[0].contains("expected f64"), "{}", lines[0]);
}

#[test]
fn missing_section_is_named() {
    let text = BASE.split("[camera]").next().unwrap();
    let lines = error_lines(text);
    assert!(lines[0].contains("missing field `camera`"), "{}", lines[0]);
}

#[test]
fn unreadable_and_non_utf8_files_name_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("nope.toml");
    let e = Profile::load(&missing).unwrap_err().to_string();
    assert!(
        e.starts_with(&format!("{}: cannot read", missing.display())),
        "{e}"
    );

    let bad = dir.path().join("latin1.toml");
    std::fs::write(&bad, b"[pipe]\nname = \"R\xf6hre\"\n").unwrap();
    let e = Profile::load(&bad).unwrap_err().to_string();
    assert!(e.starts_with(&format!("{}:", bad.display())), "{e}");
    assert!(e.contains("not UTF-8") && e.contains("offset 16"), "{e}");
}

#[test]
fn line_col_counts_lines_from_one_and_columns_in_characters() {
    let text = "ab\nØx = 1\n";
    assert_eq!(line_col(text, 0), (1, 1));
    assert_eq!(line_col(text, 2), (1, 3));
    assert_eq!(line_col(text, 3), (2, 1));
    // 'Ø' is two bytes but one column; 'x' starts at byte 5.
    assert_eq!(line_col(text, 5), (2, 2));
    // An offset inside a character, or past the end, is clamped, not a panic.
    assert_eq!(line_col(text, 4), (2, 1));
    assert_eq!(line_col(text, 999), (3, 1));
}

#[test]
fn serialised_profiles_read_back_equal() {
    let mut profiles: Vec<(String, Profile)> = shipped_profiles()
        .iter()
        .map(|f| (f.display().to_string(), Profile::load(f).unwrap()))
        .collect();
    let with_segment = with_line(
        "[camera]",
        "[[segments]]\nfrom = \"MH2\"\nto = \"MH3\"\njoint_spacing_m = 3.0\ndiameter_mm = 300.0\n\n[camera]",
    );
    profiles.push(("segment override".into(), parse(&with_segment).unwrap()));
    for (name, p) in profiles {
        let text = p.to_toml_string();
        let back = Profile::from_toml_str(&text, &name)
            .unwrap_or_else(|e| panic!("{name}: serialised profile does not load:\n{e}\n{text}"));
        assert_eq!(back, p, "{name}: round trip changed the profile:\n{text}");
    }
}

#[test]
fn survey_starts_at_the_first_manhole_unless_told_otherwise() {
    let p = parse(BASE).unwrap();
    assert_eq!(p.start_chainage_m(), 0.0);
    let p = parse(&with_line(
        "length_m = 40.0",
        "length_m = 40.0\nstart_chainage_m = 12.5",
    ))
    .unwrap();
    assert_eq!(p.start_chainage_m(), 12.5);
}

fn with_segment_override() -> Profile {
    parse(&with_line(
        "[camera]",
        "[[segments]]\nfrom = \"MH2\"\nto = \"MH3\"\njoint_spacing_m = 3.0\ndiameter_mm = 300.0\nmaterial = \"clay\"\n\n[camera]",
    ))
    .unwrap()
}

#[test]
fn segment_at_finds_the_pair_of_manholes_around_a_chainage() {
    let p = parse(BASE).unwrap();
    let ids = |c: f64| {
        let s = p.segment_at(c).unwrap();
        (s.index, s.upstream.id.clone(), s.downstream.id.clone())
    };
    assert_eq!(ids(5.0), (0, "MH1".into(), "MH2".into()));
    assert_eq!(ids(19.99), (0, "MH1".into(), "MH2".into()));
    // A manhole belongs to the segment that starts there.
    assert_eq!(ids(20.0), (1, "MH2".into(), "MH3".into()));
    assert_eq!(ids(39.0), (1, "MH2".into(), "MH3".into()));
    assert_eq!(p.segment_at(5.0).unwrap().length_m(), 20.0);
}

#[test]
fn segment_at_clamps_beyond_the_ends() {
    let p = parse(BASE).unwrap();
    assert_eq!(p.segment_at(-3.0).unwrap().index, 0);
    assert_eq!(p.segment_at(40.0).unwrap().index, 1);
    assert_eq!(p.segment_at(1e6).unwrap().index, 1);
}

#[test]
fn segment_at_is_none_with_a_single_manhole() {
    let text = BASE
        .replacen(
            "[[manholes]]\nid = \"MH2\"\nchainage_m = 20.0\n\n[[manholes]]\nid = \"MH3\"\nchainage_m = 40.0\n\n",
            "",
            1,
        );
    let p = parse(&text).unwrap();
    assert_eq!(p.manholes.len(), 1);
    assert!(p.segment_at(10.0).is_none());
    // Without segments the pipe's spacing still applies.
    assert_eq!(p.joint_spacing_at(10.0), Some(2.0));
}

#[test]
fn segment_overrides_apply_only_in_their_segment() {
    let p = with_segment_override();
    assert_eq!(p.joint_spacing_at(5.0), Some(2.0));
    assert_eq!(p.joint_spacing_at(25.0), Some(3.0));
    assert_eq!(p.joint_spacing_at(100.0), Some(3.0));
    let s0 = p.segment_at(5.0).unwrap();
    let s1 = p.segment_at(25.0).unwrap();
    assert_eq!((s0.diameter_mm, s1.diameter_mm), (450.0, 300.0));
    assert_eq!(s0.material, None);
    assert_eq!(s1.material.as_deref(), Some("clay"));
}

#[test]
fn joint_spacing_is_unknown_when_neither_pipe_nor_segment_gives_it() {
    let p = parse(&with_line("joint_spacing_m = 2.0\n", "")).unwrap();
    assert_eq!(p.pipe.joint_spacing_m, None);
    assert_eq!(p.joint_spacing_at(5.0), None);
    let text = with_line("joint_spacing_m = 2.0\n", "").replacen(
        "[camera]",
        "[[segments]]\nfrom = \"MH1\"\nto = \"MH2\"\njoint_spacing_m = 2.4\n\n[camera]",
        1,
    );
    let p = parse(&text).unwrap();
    assert_eq!(p.joint_spacing_at(5.0), Some(2.4));
    assert_eq!(p.joint_spacing_at(25.0), None);
}

#[test]
fn segment_must_join_consecutive_manholes() {
    let text = with_line(
        "[camera]",
        "[[segments]]\nfrom = \"MH1\"\nto = \"MH3\"\n\n[camera]",
    );
    let lines = error_lines(&text);
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert!(lines[0].starts_with("test.toml:21:6: "), "{}", lines[0]);
    assert!(lines[0].contains("MH1 → MH3 are not"), "{}", lines[0]);
}

#[test]
fn segment_known_joints_are_checked_with_the_file_and_key() {
    let seg = |extra: &str| {
        with_line(
            "[camera]",
            &format!("[[segments]]\nfrom = \"MH1\"\nto = \"MH2\"\n{extra}\n\n[camera]"),
        )
    };
    let p = parse(&seg("first_joint_m = 0.85")).unwrap();
    assert_eq!(p.segments[0].first_joint_m, Some(0.85));
    let p = parse(&seg("joints_m = [1.2, 3.2, 5.2]")).unwrap();
    assert_eq!(
        p.segments[0].joints_m.as_deref(),
        Some(&[1.2, 3.2, 5.2][..])
    );
    // The line of the key: [[segments]] takes [camera]'s line 19, the key is on line 22.
    for (extra, key_line, words) in [
        ("first_joint_m = -1.0", 22, "segments[0].first_joint_m"),
        ("first_joint_m = 25.0", 22, "inside the segment"),
        ("joints_m = [1.2, 30.0]", 22, "segments[0].joints_m[1] = 30"),
        (
            "joints_m = [3.0, 2.0]",
            22,
            "segments[0].joints_m must increase",
        ),
        ("first_joint_m = 1.0\njoints_m = [1.0]", 22, "not both"),
    ] {
        let lines = error_lines(&seg(extra));
        assert!(
            lines
                .iter()
                .any(|l| l.starts_with(&format!("test.toml:{key_line}:")) && l.contains(words)),
            "{extra}: {lines:?}"
        );
    }
}

#[test]
fn synth_variation_and_world_knobs_are_checked() {
    let p = parse(&format!("{BASE}\n[synth]\nvariation = \"world\"\n")).unwrap();
    assert_eq!(p.synth.unwrap().variation, "world");
    assert_eq!(
        SynthParams::default().variation,
        "plain",
        "plain until the estimator copes"
    );
    let lines = error_lines(&format!("{BASE}\n[synth]\nvariation = \"wild\"\n"));
    assert!(
        lines[0].contains("synth.variation must be plain or world"),
        "{lines:?}"
    );
    let lines = error_lines(&format!(
        "{BASE}\n[synth.world]\ntilt_deg = [6.0, 3.0]\nmouth_ring_rate = 1.5\n"
    ));
    assert!(
        lines.iter().any(|l| l.contains("synth.world.tilt_deg")),
        "{lines:?}"
    );
    assert!(
        lines
            .iter()
            .any(|l| l.contains("synth.world.mouth_ring_rate")),
        "{lines:?}"
    );
}

#[test]
fn a_profile_without_a_camera_size_takes_the_frames_and_keeps_it_ungiven_when_written() {
    let p = parse(BASE).unwrap();
    assert!(!p.camera.size_given);
    let pal = p
        .adopting_frame_size((720, 576))
        .expect("adopts the frames' size");
    assert_eq!((pal.camera.width, pal.camera.height), (720, 576));
    assert_eq!(
        pal.camera.fx, 230.0,
        "the intrinsics are the frames' own: not rescaled"
    );
    assert!(
        p.adopting_frame_size((320, 240)).is_none(),
        "nothing to change"
    );
    // Written back, the size stays ungiven.
    let again = parse(&p.to_toml_string()).unwrap();
    assert_eq!(again, p);

    let given = parse(&with_line(
        "cy = 120.0",
        "cy = 120.0\nwidth = 320\nheight = 240",
    ))
    .unwrap();
    assert!(given.camera.size_given);
    assert!(
        given.adopting_frame_size((720, 576)).is_none(),
        "a given size stays: frames of another size are rescaled"
    );
    assert_eq!(parse(&given.to_toml_string()).unwrap(), given);
}

#[test]
fn a_crs_that_is_not_an_epsg_code_is_refused_naming_the_key() {
    let text = BASE.replace("[pipe]\n", "[pipe]\ncrs = \"British grid\"\n");
    let e = parse(&text).unwrap_err().to_string();
    assert!(e.contains("pipe.crs must be EPSG:<number>"), "{e}");
    let text = BASE.replace("[pipe]\n", "[pipe]\ncrs = \"EPSG:27700\"\n");
    assert_eq!(
        parse(&text).unwrap().pipe.crs.as_deref(),
        Some("EPSG:27700")
    );
}

#[test]
fn the_camera_mount_offset_defaults_to_the_axis_and_must_lie_inside_the_bore() {
    assert_eq!(parse(BASE).unwrap().camera.mount_offset_m, [0.0, 0.0]);
    let below = with_line("cy = 120.0", "cy = 120.0\nmount_offset_m = [0.0, 0.04]");
    assert_eq!(parse(&below).unwrap().camera.mount_offset_m, [0.0, 0.04]);
    // DN 450: the axis is 0.225 m from the wall.
    let outside = with_line("cy = 120.0", "cy = 120.0\nmount_offset_m = [0.2, 0.2]");
    let lines = error_lines(&outside);
    assert!(
        lines.iter().any(|l| l.contains("camera.mount_offset_m")),
        "{lines:?}"
    );
}

#[test]
fn a_rings_look_with_no_spread_is_refused_at_its_line() {
    let text = format!("{BASE}\n[estimator]\nring_look_joint = [-0.4, 0.0]\n");
    let lines = error_lines(&text);
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert!(
        lines[0].contains("estimator.ring_look_joint must be [mean, sd]"),
        "{}",
        lines[0]
    );
    let line = BASE.lines().count() + 3;
    assert!(
        lines[0].starts_with(&format!("test.toml:{line}:")),
        "{}",
        lines[0]
    );
    // A measured look (as `tune` writes it) is taken.
    let ok = format!("{BASE}\n[estimator]\nring_look_joint = [-0.39, 0.1]\n");
    assert_eq!(parse(&ok).unwrap().estimator.ring_look_joint, [-0.39, 0.1]);
}
