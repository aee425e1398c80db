//! Regression tests from fuzzing (issue 6). Each test replays one input a fuzz target found
//! (named for the input) through the same property the target checks: the check functions
//! are shared with the libFuzzer targets (`fuzz/fuzz_targets/checks.rs`). How to fuzz and
//! what was found: docs/reliability.md.

#[path = "../fuzz/fuzz_targets/checks.rs"]
mod checks;

/// The seed shapes of every target pass their property (a smoke test of the harness).
#[test]
fn seeds_pass_their_checks() {
    for f in std::fs::read_dir("profiles").unwrap() {
        checks::profile(&std::fs::read(f.unwrap().path()).unwrap());
    }
    for f in std::fs::read_dir("tests/bad_inputs/profiles").unwrap() {
        checks::profile(&std::fs::read(f.unwrap().path()).unwrap());
    }
    checks::run_csv(b"\x00frame,t_s,odometry_m\n0,0.0,0.0\n1,0.1,\n");
    checks::run_csv(b"\x01frame,joint,manhole\n0,1,\n");
    checks::run_csv(b"\x02frame,chainage_m\n0,0.0\n");
    for f in std::fs::read_dir("fuzz/seeds/surveylog").unwrap() {
        checks::surveylog(&std::fs::read(f.unwrap().path()).unwrap());
    }
    checks::slcan(b"t1418A400640028230000");
    checks::slcan(b"T1234567F80102030405060708");
    checks::modbus(b"\x01\x03\x00\x10\x00\x02");
}

/// slcan crash-80324564dc15a97b6e05a6e043a2f8ed69d819bc: `t823…` decoded as a *standard*
/// frame with id 0x823, wider than 11 bits, which re-encodes as `t023…` (a different frame).
/// Fixed in `slcan_decode`: ids wider than 11 (`t`) / 29 (`T`) bits are rejected.
#[test]
fn slcan_t823_standard_id_wider_than_11_bits() {
    let input = b"t8231418A4\0\0\0\x150028230000";
    checks::slcan(input);
    assert_eq!(pipescout::hw::can::slcan_decode(input), None);
    assert_eq!(pipescout::hw::can::slcan_decode(b"t8000"), None);
    assert_eq!(pipescout::hw::can::slcan_decode(b"TFFFFFFFF0"), None);
    assert!(pipescout::hw::can::slcan_decode(b"t7FF0").is_some());
    assert!(pipescout::hw::can::slcan_decode(b"T1FFFFFFF0").is_some());
}

/// The RTU-answer check on hand-made answers: good answers decode and re-encode exactly;
/// a wrong CRC, a wrong slave, a short answer and an exception all fail the poll cleanly.
#[test]
fn modbus_rtu_answers_decode_and_reencode() {
    // selector 6/7/8: well-formed answer for hub / press / gimbal, words from the input.
    for driver in 0u8..3 {
        let mut input = vec![6 + driver];
        input.extend((0u8..16).map(|i| i.wrapping_mul(37) ^ 0x80));
        assert!(
            checks::modbus_rtu(&input),
            "driver {driver}: a good answer failed"
        );
        // all-ones words: negative speeds, i32::MIN-ish encoders, every fault bit
        let mut ones = vec![6 + driver];
        ones.extend([0xFF; 16]);
        assert!(
            checks::modbus_rtu(&ones),
            "driver {driver}: all-ones answer failed"
        );
    }
    // raw garbage, a CRC-correct frame from the wrong slave, an exception answer
    assert!(!checks::modbus_rtu(b"\x00\x01\x03\x10garbage"));
    assert!(!checks::modbus_rtu(b"\x03\x09\x03\x10\x00\x01\x00\x02"));
    assert!(!checks::modbus_rtu(b"\x03\x01\x83\x02"));
    assert!(!checks::modbus_rtu(b""));
    // a good answer with one bit flipped: the CRC catches it
    let mut flipped = vec![6u8];
    flipped.extend([0x11; 16]);
    assert!(checks::modbus_rtu(&flipped));
    let hub_slave = pipescout::profile::Profile::demo().hardware.hubs[0].slave;
    let mut frame = vec![hub_slave, 0x03, 16];
    frame.extend([0x11; 16]);
    let crc = pipescout::hw::sim::modbus_crc(&frame);
    frame.extend(crc.to_le_bytes());
    let mut raw = vec![0u8];
    raw.extend(&frame);
    assert!(checks::modbus_rtu(&raw), "the same answer as raw bytes");
    raw[6] ^= 0x04;
    assert!(!checks::modbus_rtu(&raw), "a corrupted answer was accepted");
}

/// modbus_rtu crash-2b3404b8e9a5082b5af3c151aa59177a4142eb30: the press actuator asked for 4
/// registers and got a well-framed answer (good CRC) carrying 1. tokio-modbus's
/// `read_holding_registers` checks the count with a `debug_assert_eq!`, so with debug
/// assertions on (fuzz and debug builds) the bus task panicked and the bus died; in release
/// the assertion is compiled out and our own count check refused the answer. Fixed in
/// `hw::rs485`: reads go through `Client::call` and the count is checked by us only. The
/// input is also a seed of the fuzz target (fuzz/seeds/modbus_rtu/), so CI's fuzz run,
/// built with debug assertions, replays it.
#[test]
fn modbus_rtu_answer_with_fewer_words_than_asked_fails_the_poll() {
    let input =
        std::fs::read("fuzz/seeds/modbus_rtu/crash-2b3404b8e9a5082b5af3c151aa59177a4142eb30")
            .unwrap();
    assert_eq!(input, [58, 3, 3, 2, 0, 0]);
    assert!(
        !checks::modbus_rtu(&input),
        "a 1-word answer to a 4-word read was taken"
    );
}
