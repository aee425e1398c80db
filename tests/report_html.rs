//! The HTML report rendered in headless Chromium (Debian's `chromium`) to a PNG: the test
//! fails on any console message (the report has no scripts, so any message is an error: a
//! blocked fetch, a broken image, a CSP violation). A page with a script error is rendered
//! first as a control, to show console messages are seen. Without chromium the test prints
//! `SKIP (not run)` and returns; under CI (CI=true) it fails instead, since install.sh
//! installs chromium.

use pipescout::commands::report::{run, ReportArgs};
use pipescout::profile::Profile;
use pipescout::report::Standard;
use std::path::{Path, PathBuf};
use std::process::Command;

fn chromium() -> Option<PathBuf> {
    ["chromium", "chromium-browser"].iter().find_map(|name| {
        let ok = Command::new(name)
            .arg("--version")
            .output()
            .ok()?
            .status
            .success();
        ok.then(|| PathBuf::from(name))
    })
}

/// Render `page` to `png`; the console messages Chromium logged.
fn render(chromium: &Path, page: &Path, png: &Path) -> Vec<String> {
    let out = Command::new(chromium)
        .args([
            "--headless",
            "--disable-gpu",
            "--no-sandbox",
            "--hide-scrollbars",
            "--enable-logging=stderr",
            "--v=0",
            "--window-size=1100,1500",
        ])
        .arg(format!("--screenshot={}", png.display()))
        .arg(format!("file://{}", page.display()))
        .output()
        .expect("chromium runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stderr)
        .lines()
        .filter(|l| l.contains(":CONSOLE"))
        .map(str::to_string)
        .collect()
}

#[test]
fn the_html_report_renders_in_chromium_without_console_errors() {
    let Some(chromium) = chromium() else {
        if std::env::var_os("CI").is_some() {
            panic!("chromium is missing under CI: install.sh should have installed it");
        }
        eprintln!("SKIP (not run): chromium is missing; run install.sh");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    // The control: a script error and a blocked fetch are seen.
    let bad = dir.path().join("bad.html");
    std::fs::write(
        &bad,
        "<!DOCTYPE html><html><head><meta http-equiv=\"Content-Security-Policy\" \
         content=\"default-src 'none'; script-src 'unsafe-inline'\"></head><body>\
         <img src=\"http://127.0.0.1:9/x.png\"><script>undefinedFn();</script></body></html>",
    )
    .unwrap();
    let messages = render(&chromium, &bad, &dir.path().join("bad.png"));
    assert!(
        messages.iter().any(|m| m.contains("undefinedFn")),
        "the control's script error was not seen: {messages:?}"
    );
    let args = ReportArgs {
        log: Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/report/survey.jsonl"),
        out: dir.path().join("report"),
        standard: Standard::En13508,
        operator: Some("A. Crew".into()),
    };
    run(&Profile::demo(), &args).unwrap();
    let page = args.out.join("report.html");
    let html = std::fs::read_to_string(&page).unwrap();
    assert!(
        html.contains("data:image/png;base64,"),
        "the snapshot is not embedded"
    );
    assert!(
        html.matches("<svg").count() >= 3,
        "one track plot and a strip per segment"
    );
    let png = dir.path().join("report.png");
    let messages = render(&chromium, &page, &png);
    assert!(messages.is_empty(), "console messages: {messages:#?}");
    let bytes = std::fs::read(&png).unwrap();
    assert!(
        bytes.starts_with(b"\x89PNG") && bytes.len() > 20_000,
        "{} bytes",
        bytes.len()
    );
    if let Ok(keep) = std::env::var("PIPESCOUT_KEEP_REPORT_PNG") {
        std::fs::copy(&png, keep).unwrap();
    }
}
