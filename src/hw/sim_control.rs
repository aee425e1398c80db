//! Driving the simulated robot of `pipescout sim-hw` from outside: fault specs given on the
//! command line (`--fault DEVICE:KIND[=ARG][@T_S]`) and a line protocol on a Unix-domain
//! control socket (`--control PATH`), so the real binary can be tested end to end.
//!
//! Control protocol: one command per line, one JSON answer line each.
//!
//! | command | answer |
//! |---|---|
//! | `fault DEVICE KIND[=ARG]` | `{"ok":true}` |
//! | `clear DEVICE` | `{"ok":true}` |
//! | `state` | `{"t_s":…,"hubs":{NAME:[l_rpm,r_rpm]},"values":{NAME:value},"cutter_enabled":b,"hub_enabled":{NAME:b}}` |
//! | `record on` / `record off` | `{"ok":true}` |
//! | `events` | `{"events":[{"t_s":…,"device":…,"addr":…,"value":…} or {"t_s":…,"can_id":…,"data":[…]}]}` (drains the log) |
//! | `watchdogs` | `{NAME: ms or null}` (null: the device has no watchdog; 0: off / never set) |
//! | anything else | `{"ok":false,"error":"…"}` |

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde_json::{json, Map, Value};

use super::sim::{BusEvent, SimFault, SimHandle, SimRobot};

/// The fault kinds a spec or a `fault` command may name.
pub const FAULT_KINDS: &str =
    "silent, garbage, bad-crc, fault-bits=0xNNNN, over-current, slip=FACTOR, stale, stop-reply-lost";

/// What a `--fault` spec does to its device.
#[derive(Debug, Clone, PartialEq)]
pub enum FaultAction {
    Inject(SimFault),
    Clear,
}

/// One `--fault DEVICE:KIND[=ARG][@T_S]` (or `DEVICE:clear@T_S`).
#[derive(Debug, Clone, PartialEq)]
pub struct FaultSpec {
    pub device: String,
    pub action: FaultAction,
    /// Seconds after the simulator started.
    pub at_s: f64,
}

/// Options of `pipescout sim-hw` beyond the profile.
#[derive(Debug, Clone, Default)]
pub struct SimHwOptions {
    pub faults: Vec<FaultSpec>,
    pub control: Option<PathBuf>,
}

/// Parse a fault kind: `silent`, `garbage`, `bad-crc`, `fault-bits=0xNNNN` (or decimal),
/// `over-current`, `slip=FACTOR`, `stale`, `stop-reply-lost`.
pub fn parse_fault_kind(s: &str) -> Result<SimFault, String> {
    let (kind, arg) = match s.split_once('=') {
        Some((k, a)) => (k, Some(a)),
        None => (s, None),
    };
    let no_arg = |f: SimFault| match arg {
        None => Ok(f),
        Some(_) => Err(format!("fault kind {kind:?} takes no argument")),
    };
    match kind {
        "silent" => no_arg(SimFault::Silent),
        "garbage" => no_arg(SimFault::Garbage),
        "bad-crc" => no_arg(SimFault::BadCrc),
        "over-current" => no_arg(SimFault::OverCurrent),
        "stale" => no_arg(SimFault::Stale),
        "stop-reply-lost" => no_arg(SimFault::StopReplyLost),
        "fault-bits" => {
            let a = arg.ok_or("fault-bits needs a value: fault-bits=0xNNNN")?;
            let v = match a.strip_prefix("0x").or_else(|| a.strip_prefix("0X")) {
                Some(h) => u16::from_str_radix(h, 16),
                None => a.parse::<u16>(),
            };
            v.map(SimFault::FaultBits)
                .map_err(|_| format!("fault-bits value {a:?} is not a 16-bit number (0xNNNN)"))
        }
        "slip" => {
            let a = arg.ok_or("slip needs a factor: slip=FACTOR")?;
            match a.parse::<f64>() {
                Ok(k) if k.is_finite() && k >= 0.0 => Ok(SimFault::SlipLeft(k)),
                _ => Err(format!("slip factor {a:?} is not a finite number >= 0")),
            }
        }
        _ => Err(format!(
            "unknown fault kind {kind:?} (kinds: {FAULT_KINDS})"
        )),
    }
}

fn check_device(device: &str, devices: &[String]) -> Result<(), String> {
    if devices.iter().any(|d| d == device) {
        Ok(())
    } else {
        Err(format!(
            "unknown device {device:?} (devices: {})",
            devices.join(", ")
        ))
    }
}

/// Parse `DEVICE:KIND[=ARG][@T_S]` or `DEVICE:clear[@T_S]` against the profile's devices.
pub fn parse_fault_spec(spec: &str, devices: &[String]) -> Result<FaultSpec, String> {
    let bad = |why: String| {
        format!(
            "bad fault spec {spec:?}: {why}; expected DEVICE:KIND[=ARG][@T_S] or DEVICE:clear@T_S"
        )
    };
    let (device, rest) = spec
        .split_once(':')
        .ok_or_else(|| bad("no ':' between device and kind".into()))?;
    check_device(device, devices).map_err(bad)?;
    let (kind, at_s) = match rest.rsplit_once('@') {
        Some((k, t)) => match t.parse::<f64>() {
            Ok(t) if t.is_finite() && t >= 0.0 => (k, t),
            _ => return Err(bad(format!("time {t:?} is not a number of seconds >= 0"))),
        },
        None => (rest, 0.0),
    };
    let action = if kind == "clear" {
        FaultAction::Clear
    } else {
        FaultAction::Inject(parse_fault_kind(kind).map_err(|e| {
            if e.starts_with("unknown fault kind") {
                bad(format!(
                    "unknown fault kind {kind:?} (kinds: {FAULT_KINDS}, clear)"
                ))
            } else {
                bad(e)
            }
        })?)
    };
    Ok(FaultSpec {
        device: device.to_string(),
        action,
        at_s,
    })
}

/// Apply one spec's action now.
pub fn apply_fault_spec(h: &SimHandle, spec: &FaultSpec) {
    match &spec.action {
        FaultAction::Inject(f) => {
            h.inject(&spec.device, f.clone());
        }
        FaultAction::Clear => h.clear_faults(&spec.device),
    }
}

fn ok() -> Value {
    json!({"ok": true})
}

fn err(msg: impl Into<String>) -> Value {
    json!({"ok": false, "error": msg.into()})
}

fn event_json(t_s: f64, ev: &BusEvent) -> Value {
    match ev {
        BusEvent::Write {
            device,
            addr,
            value,
        } => json!({"t_s": t_s, "device": device, "addr": addr, "value": value}),
        BusEvent::Can(f) => json!({"t_s": t_s, "can_id": f.id, "data": f.payload()}),
    }
}

/// Answer one control-protocol line (without its newline) against a simulated world.
/// Always one line of JSON, never a panic.
pub fn handle_command(h: &SimHandle, line: &str) -> String {
    let words: Vec<&str> = line.split_whitespace().collect();
    let devices = h.device_names();
    let v = match words.as_slice() {
        ["fault", device, kind] => match check_device(device, &devices)
            .and_then(|_| parse_fault_kind(kind))
        {
            Ok(f) => {
                h.inject(device, f);
                ok()
            }
            Err(e) => err(e),
        },
        ["clear", device] => match check_device(device, &devices) {
            Ok(()) => {
                h.clear_faults(device);
                ok()
            }
            Err(e) => err(e),
        },
        ["state"] => state_json(h),
        ["record", "on"] => {
            h.record_bus(true);
            ok()
        }
        ["record", "off"] => {
            h.record_bus(false);
            ok()
        }
        ["events"] => {
            // The untimed log fills alongside; drain it too so it never grows unread.
            let _ = h.take_bus_log();
            let events: Vec<Value> = h
                .take_timed_bus_log()
                .iter()
                .map(|(t, e)| event_json(*t, e))
                .collect();
            json!({ "events": events })
        }
        ["watchdogs"] => {
            let mut m = Map::new();
            for d in &devices {
                let ms = h.watchdog_ms(d).flatten();
                m.insert(d.clone(), ms.map_or(Value::Null, Value::from));
            }
            Value::Object(m)
        }
        [] => err("empty command (commands: fault DEVICE KIND[=ARG], clear DEVICE, state, record on|off, events, watchdogs)"),
        _ => err(format!(
            "unknown command {:?} (commands: fault DEVICE KIND[=ARG], clear DEVICE, state, \
             record on|off, events, watchdogs)",
            line.trim()
        )),
    };
    v.to_string()
}

fn state_json(h: &SimHandle) -> Value {
    let hw = h.hardware();
    let mut hubs = Map::new();
    let mut hub_enabled = Map::new();
    for hub in &hw.hubs {
        if let Some([l, r]) = h.hub_rpm(&hub.name) {
            hubs.insert(hub.name.clone(), json!([l, r]));
        }
        if let Some(e) = h.hub_enabled(&hub.name) {
            hub_enabled.insert(hub.name.clone(), json!(e));
        }
    }
    let mut values = Map::new();
    let mut named = vec![hw.press.name.clone()];
    named.extend(hw.arm_pitch.iter().map(|j| j.actuator.name.clone()));
    named.push(hw.gimbal.name.clone());
    named.push(hw.roll.name.clone());
    named.push(hw.cutter.name.clone());
    for n in named {
        if let Some(v) = h.value(&n) {
            values.insert(n, json!(v));
        }
    }
    json!({
        "t_s": h.now_s(),
        "hubs": hubs,
        "values": values,
        "cutter_enabled": h.cutter_enabled(),
        "hub_enabled": hub_enabled,
    })
}

/// Bind the control socket: a stale socket file is removed first; any other existing file
/// is refused.
pub fn bind_control(path: &Path) -> anyhow::Result<tokio::net::UnixListener> {
    use std::os::unix::fs::FileTypeExt;
    match std::fs::symlink_metadata(path) {
        Ok(m) if m.file_type().is_socket() => std::fs::remove_file(path).map_err(|e| {
            anyhow::anyhow!(
                "cannot remove the old control socket {}: {e}",
                path.display()
            )
        })?,
        Ok(_) => anyhow::bail!(
            "control socket {} exists and is not a socket; refusing to replace it",
            path.display()
        ),
        Err(_) => {}
    }
    tokio::net::UnixListener::bind(path)
        .map_err(|e| anyhow::anyhow!("cannot listen on control socket {}: {e}", path.display()))
}

/// Serve control clients one line at a time, each client on its own task, until dropped.
pub async fn serve_control(listener: tokio::net::UnixListener, h: SimHandle) {
    use tokio::io::{AsyncBufReadExt, AsyncWriteExt, BufReader};
    loop {
        let stream = match listener.accept().await {
            Ok((s, _)) => s,
            Err(e) => {
                tracing::warn!("control socket accept failed: {e}");
                tokio::time::sleep(Duration::from_millis(50)).await;
                continue;
            }
        };
        let h = h.clone();
        tokio::spawn(async move {
            let (rd, mut wr) = stream.into_split();
            let mut lines = BufReader::new(rd).lines();
            // A client that goes away (or sends non-UTF-8) ends only its own task.
            while let Ok(Some(line)) = lines.next_line().await {
                let mut answer = handle_command(&h, &line);
                answer.push('\n');
                if wr.write_all(answer.as_bytes()).await.is_err() {
                    break;
                }
            }
        });
    }
}

/// `pipescout sim-hw`: start the simulated robot on pty pairs, apply the fault specs at their
/// times, serve the control socket, print the ports, and run until Ctrl-C or SIGTERM.
pub fn run_sim_hw_with(
    profile: &crate::profile::Profile,
    opts: &SimHwOptions,
) -> anyhow::Result<()> {
    use std::io::Write;
    let rt = tokio::runtime::Runtime::new()?;
    rt.block_on(async {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        let sim = SimRobot::start(&profile.hardware, 1)?;
        let start = tokio::time::Instant::now();
        let mut tasks = Vec::new();
        for spec in &opts.faults {
            if spec.at_s <= 0.0 {
                apply_fault_spec(&sim.handle, spec);
                continue;
            }
            let (h, spec) = (sim.handle.clone(), spec.clone());
            tasks.push(tokio::spawn(async move {
                tokio::time::sleep_until(start + Duration::from_secs_f64(spec.at_s)).await;
                apply_fault_spec(&h, &spec);
            }));
        }
        if let Some(path) = &opts.control {
            let listener = bind_control(path)?;
            tasks.push(tokio::spawn(serve_control(listener, sim.handle.clone())));
        }
        let mut out = std::io::stdout().lock();
        writeln!(
            out,
            "simulated robot running; point the profile's [hardware] at:"
        )?;
        for (bus, port) in &sim.rs485_ports {
            writeln!(out, "  rs485 bus {bus:?}: port = {port:?}")?;
        }
        writeln!(
            out,
            "  can bus {:?}: kind = \"slcan\", port = {:?}",
            profile.hardware.can.name, sim.slcan_port
        )?;
        if let Some(path) = &opts.control {
            writeln!(out, "control socket: {:?}", path.display().to_string())?;
        }
        writeln!(out, "press Ctrl-C to stop")?;
        out.flush()?;
        drop(out);
        tokio::select! {
            r = tokio::signal::ctrl_c() => r?,
            _ = term.recv() => {}
        }
        for t in &tasks {
            t.abort();
        }
        drop(sim);
        if let Some(path) = &opts.control {
            let _ = std::fs::remove_file(path);
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::hardware::HardwareConfig;

    fn names() -> Vec<String> {
        SimHandle::new(&HardwareConfig::default(), 1).device_names()
    }

    #[test]
    fn fault_specs_parse_with_arguments_and_times() {
        let d = names();
        let p = |s: &str| parse_fault_spec(s, &d);
        assert_eq!(
            p("press:silent@0.5").unwrap(),
            FaultSpec {
                device: "press".into(),
                action: FaultAction::Inject(SimFault::Silent),
                at_s: 0.5
            }
        );
        assert_eq!(
            p("hub-front:fault-bits=0x0400").unwrap().action,
            FaultAction::Inject(SimFault::FaultBits(0x0400))
        );
        assert_eq!(
            p("hub-front:slip=3@2").unwrap(),
            FaultSpec {
                device: "hub-front".into(),
                action: FaultAction::Inject(SimFault::SlipLeft(3.0)),
                at_s: 2.0
            }
        );
        assert_eq!(
            p("roll:stale").unwrap().action,
            FaultAction::Inject(SimFault::Stale)
        );
        assert_eq!(p("cutter:over-current").unwrap().at_s, 0.0);
        assert_eq!(
            p("gimbal:bad-crc").unwrap().action,
            FaultAction::Inject(SimFault::BadCrc)
        );
        assert_eq!(
            p("press:garbage").unwrap().action,
            FaultAction::Inject(SimFault::Garbage)
        );
        let c = p("press:clear@4.25").unwrap();
        assert_eq!((c.action, c.at_s), (FaultAction::Clear, 4.25));
    }

    #[test]
    fn bad_fault_specs_name_the_spec_and_the_valid_choices() {
        let d = names();
        let e = parse_fault_spec("wheel:silent", &d).unwrap_err();
        assert!(
            e.contains("\"wheel:silent\"") && e.contains("unknown device \"wheel\""),
            "{e}"
        );
        assert!(
            e.contains("hub-front") && e.contains("press") && e.contains("roll"),
            "{e}"
        );
        let e = parse_fault_spec("press:melt", &d).unwrap_err();
        assert!(
            e.contains("\"press:melt\"") && e.contains("unknown fault kind \"melt\""),
            "{e}"
        );
        assert!(
            e.contains("bad-crc") && e.contains("stale") && e.contains("clear"),
            "{e}"
        );
        for bad in [
            "press",
            "press:silent@x",
            "press:silent@-1",
            "press:fault-bits",
            "press:fault-bits=0xZZ",
            "press:slip=nan",
            "press:silent=3",
        ] {
            let e = parse_fault_spec(bad, &d).unwrap_err();
            assert!(e.contains(&format!("{bad:?}")), "{bad}: {e}");
        }
    }

    #[test]
    fn control_commands_answer_one_json_line_each() {
        let h = SimHandle::new(&HardwareConfig::default(), 1);
        let j = |line: &str| -> Value {
            let a = handle_command(&h, line);
            assert!(!a.contains('\n'), "{a}");
            serde_json::from_str(&a).unwrap()
        };
        let s = j("state");
        assert!(s["t_s"].as_f64().unwrap() >= 0.0);
        assert_eq!(s["hubs"]["hub-front"], json!([0.0, 0.0]));
        assert_eq!(s["hub_enabled"]["hub-rear"], json!(false));
        assert_eq!(s["values"]["press"], json!(0.0));
        assert!(s["values"]["roll"].is_number() && s["values"]["cutter"].is_number());
        assert_eq!(s["cutter_enabled"], json!(false));

        assert_eq!(j("fault press silent"), json!({"ok": true}));
        assert_eq!(j("fault hub-front fault-bits=0x0004"), json!({"ok": true}));
        assert_eq!(j("clear press"), json!({"ok": true}));
        for bad in [
            "fault wheel silent",
            "fault press melt",
            "clear wheel",
            "jump",
            "",
            "record maybe",
        ] {
            let a = j(bad);
            assert_eq!(a["ok"], json!(false), "{bad}: {a}");
            assert!(
                a["error"].as_str().is_some_and(|e| !e.is_empty()),
                "{bad}: {a}"
            );
        }

        let w = j("watchdogs");
        assert_eq!(w["gimbal"], Value::Null);
        assert_eq!(w["hub-front"], json!(0));
        assert_eq!(w["roll"], json!(0));
        assert_eq!(w["cutter"], json!(0));

        assert_eq!(j("record on"), json!({"ok": true}));
        assert_eq!(j("events"), json!({"events": []}));
        assert_eq!(j("record off"), json!({"ok": true}));
    }

    /// Traffic through the real byte-level server shows in `events` and `watchdogs`.
    #[tokio::test]
    async fn events_and_watchdogs_follow_bus_traffic() {
        use tokio::io::{AsyncReadExt, AsyncWriteExt};
        let hw = HardwareConfig::default();
        let h = SimHandle::new(&hw, 1);
        let hub = hw.hubs[0].clone();
        let (mut ours, theirs) = tokio::io::duplex(256);
        let srv = {
            let h = h.clone();
            let bus = hub.bus.clone();
            tokio::spawn(async move { h.serve_modbus(&bus, theirs).await })
        };
        assert_eq!(handle_command(&h, "record on"), r#"{"ok":true}"#);
        let mut req = vec![hub.slave, 0x06, 0x20, 0x00, 0x00, 100];
        req.extend(super::super::sim::modbus_crc(&req).to_le_bytes());
        ours.write_all(&req).await.unwrap();
        let mut echo = [0u8; 8];
        tokio::time::timeout(Duration::from_secs(2), ours.read_exact(&mut echo))
            .await
            .expect("reply in time")
            .unwrap();
        assert_eq!(echo.to_vec(), req);
        let ev: Value = serde_json::from_str(&handle_command(&h, "events")).unwrap();
        let evs = ev["events"].as_array().unwrap();
        assert_eq!(evs.len(), 1, "{ev}");
        assert_eq!(evs[0]["device"], json!(hub.name));
        assert_eq!(evs[0]["addr"], json!(0x2000));
        assert_eq!(evs[0]["value"], json!(100));
        assert!(evs[0]["t_s"].as_f64().unwrap() >= 0.0);
        let again: Value = serde_json::from_str(&handle_command(&h, "events")).unwrap();
        assert_eq!(again, json!({"events": []}), "events drains the log");
        let w: Value = serde_json::from_str(&handle_command(&h, "watchdogs")).unwrap();
        assert_eq!(w[&hub.name], json!(100));
        srv.abort();
    }
}
