//! The properties each fuzz target checks, shared by the libFuzzer targets in this folder
//! and by the stable-toolchain fallback fuzzer and regression tests in
//! `tests/fuzz_regressions.rs` (included there with `#[path]`). Every function takes the raw
//! fuzz input and panics only when a property is broken.
#![allow(dead_code)]

use pipescout::hw::can::{slcan_decode, slcan_encode, CanFrame};
use pipescout::hw::devices::{decode_faults, rmd_decode_status2};
use pipescout::hw::sim::modbus_crc;
use pipescout::profile::hardware::FaultBit;
use pipescout::profile::Profile;
use std::io::Write;

/// Profile loader: never panics; a profile that loads round-trips through `to_toml_string`.
pub fn profile(data: &[u8]) {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    if let Ok(p) = Profile::from_toml_str(text, "fuzz") {
        let back = p.to_toml_string();
        let q = Profile::from_toml_str(&back, "fuzz-roundtrip")
            .unwrap_or_else(|e| panic!("a loaded profile does not reload: {e}\n{back}"));
        assert_eq!(p, q, "profile does not round-trip:\n{back}");
    }
}

/// Recorded-run CSV readers: byte 0 picks the reader, the rest is the file. Never panics.
pub fn run_csv(data: &[u8]) {
    let Some((&which, body)) = data.split_first() else {
        return;
    };
    let mut f = tempfile::NamedTempFile::new().expect("temp file");
    f.write_all(body).expect("write temp file");
    f.flush().expect("flush temp file");
    let path = f.path();
    match which % 3 {
        0 => drop(pipescout::source::read_run_csv(path)),
        1 => drop(pipescout::source::read_labels(path)),
        _ => drop(pipescout::source::read_truth(path)),
    }
}

/// Survey-log reader: never panics.
pub fn surveylog(data: &[u8]) {
    let _ = pipescout::surveylog::parse_log(data, "fuzz");
}

/// SLCAN: decoding any line never panics; a decoded frame is a valid CAN frame whose
/// encoding decodes to the same frame; any valid frame built from the input round-trips.
pub fn slcan(data: &[u8]) {
    if let Some(f) = slcan_decode(data) {
        assert!(f.len <= 8, "decoded len {} > 8", f.len);
        let max = if f.extended { 0x1FFF_FFFF } else { 0x7FF };
        assert!(
            f.id <= max,
            "decoded an out-of-range {} id 0x{:X} from {:?}",
            if f.extended { "extended" } else { "standard" },
            f.id,
            String::from_utf8_lossy(data)
        );
        let enc = slcan_encode(&f);
        let line = enc.strip_suffix('\r').expect("encoding ends in CR");
        assert_eq!(
            slcan_decode(line.as_bytes()),
            Some(f),
            "re-encoded as {line:?}"
        );
    }
    // A frame built from the bytes: id from 4 bytes, flag, len, data.
    if data.len() >= 6 {
        let raw = u32::from_le_bytes([data[0], data[1], data[2], data[3]]);
        let extended = data[4] & 1 == 1;
        let id = if extended {
            raw & 0x1FFF_FFFF
        } else {
            raw & 0x7FF
        };
        let len = (data[5] % 9) as usize;
        let mut d = [0u8; 8];
        for (i, b) in data[6..].iter().take(len).enumerate() {
            d[i] = *b;
        }
        let f = CanFrame {
            id,
            extended,
            len: len as u8,
            data: d,
        };
        let enc = slcan_encode(&f);
        let line = enc.strip_suffix('\r').expect("encoding ends in CR");
        assert_eq!(slcan_decode(line.as_bytes()), Some(f), "{line:?}");
    }
}

/// Modbus / device decoding. The RTU framing itself is tokio-modbus's (no pure decoder
/// in src); what src owns and this checks: the CRC helper (a frame with its CRC appended
/// low byte first has residue 0, and any corrupted byte is detected), the status-word
/// fault decoder (every set bit is named; unknown bits are one fatal entry) and the RMD
/// status-2 decoder (no panic, finite values).
pub fn modbus(data: &[u8]) {
    let mut frame = data.to_vec();
    let crc = modbus_crc(&frame);
    frame.extend(crc.to_le_bytes());
    assert_eq!(
        modbus_crc(&frame),
        0,
        "CRC residue of a framed message is not 0"
    );
    if !data.is_empty() {
        let i = data[0] as usize % frame.len();
        frame[i] ^= 0x01;
        assert_ne!(
            modbus_crc(&frame),
            0,
            "single-bit error at byte {i} not detected"
        );
    }
    if data.len() >= 2 {
        let word = u16::from_le_bytes([data[0], data[1]]);
        let bits: Vec<FaultBit> = data[2..]
            .chunks(2)
            .take(16)
            .enumerate()
            .map(|(i, c)| FaultBit {
                mask: u16::from(c[0]) << 8 | u16::from(*c.get(1).unwrap_or(&0)),
                name: format!("f{i}"),
                fatal: c[0] & 1 == 1,
            })
            .collect();
        let faults = decode_faults(word, &bits);
        let known: u16 = bits.iter().fold(0, |a, b| a | b.mask);
        let named = bits.iter().filter(|b| word & b.mask != 0).count();
        let unknown = usize::from(word & !known != 0);
        assert_eq!(faults.len(), named + unknown);
        if word == 0 {
            assert!(faults.is_empty());
        }
    }
    if data.len() >= 12 {
        let f = CanFrame::new(
            u32::from_le_bytes([data[0], data[1], data[2], data[3]]),
            &data[4..12],
        );
        let s = rmd_decode_status2(&f, 0.01);
        assert!(s.angle_deg.is_finite() && s.speed_dps.is_finite() && s.current_a.is_finite());
    }
}
