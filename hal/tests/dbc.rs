//! `docs/protocol.dbc` is the single source of truth: this test parses it with `can-dbc` and
//! checks that the codec's table (`hal::protocol::MESSAGES`) and the codec's actual bytes agree
//! with it for every message and signal, then has standard Python tools (cantools, python-can)
//! decode a candump log of our frames with the DBC.

use std::path::{Path, PathBuf};
use std::process::Command;

use can_dbc::{
    AttributeValue, ByteOrder, Comment, Dbc, MessageId, NumericValue, ValueDescription, ValueType,
};
use hal::protocol::{self, CommandFrame, MESSAGES, Message, SensorFrame, StatsFrame};
use hal::{Axis, AxisSample, CanFrame, NodeStatus, PhaseRefs};

fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn load_dbc() -> Dbc {
    let path = repo_root().join("docs/protocol.dbc");
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", path.display()));
    Dbc::try_from(text.as_str()).unwrap_or_else(|e| panic!("can-dbc cannot parse the DBC: {e:?}"))
}

fn numeric(v: &NumericValue) -> f64 {
    match v {
        NumericValue::Uint(u) => *u as f64,
        NumericValue::Int(i) => *i as f64,
        NumericValue::Double(d) => *d,
    }
}

fn close(a: f64, b: f64) -> bool {
    // Factors are written with 17 significant digits in the DBC; allow 1e-12 relative.
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1e-300)
}

fn dbc_message(dbc: &Dbc, id: u16) -> &can_dbc::Message {
    dbc.messages
        .iter()
        .find(|m| m.id == MessageId::Standard(id))
        .unwrap_or_else(|| panic!("message {id:#05x} missing from the DBC"))
}

#[test]
fn dbc_and_codec_table_agree_on_every_message_and_signal() {
    let dbc = load_dbc();
    let nodes: Vec<&str> = dbc.nodes.iter().map(|n| n.0.as_str()).collect();
    assert_eq!(nodes, ["CTRL", "IONODE"]);
    assert_eq!(
        dbc.messages.len(),
        MESSAGES.len(),
        "DBC and codec list different messages"
    );

    let mut signals_checked = 0;
    for spec in MESSAGES {
        let m = dbc_message(&dbc, spec.id);
        assert_eq!(m.name, spec.name, "{:#05x}", spec.id);
        assert_eq!(m.size, u64::from(spec.dlc), "{}: DLC", spec.name);
        assert_eq!(
            m.transmitter.as_deref(),
            Some(spec.sender.dbc_name()),
            "{}: sender",
            spec.name
        );
        assert_eq!(
            m.signals.len(),
            spec.signals.len(),
            "{}: signal count",
            spec.name
        );
        for s in spec.signals {
            let d = m
                .signals
                .iter()
                .find(|d| d.name == s.name)
                .unwrap_or_else(|| panic!("{}.{} missing from the DBC", spec.name, s.name));
            let what = format!("{}.{}", spec.name, s.name);
            assert_eq!(d.start_bit, u64::from(s.start_bit), "{what}: start bit");
            assert_eq!(d.size, u64::from(s.len), "{what}: length");
            assert_eq!(d.byte_order, ByteOrder::LittleEndian, "{what}: byte order");
            let signed = d.value_type == ValueType::Signed;
            assert_eq!(signed, s.signed, "{what}: sign");
            assert!(
                close(d.factor, s.factor),
                "{what}: factor {} vs {}",
                d.factor,
                s.factor
            );
            assert!(
                close(d.offset, s.offset) || d.offset == s.offset,
                "{what}: offset"
            );
            assert!(close(numeric(&d.min), s.min) || s.min == 0.0 && numeric(&d.min) == 0.0);
            assert!(
                close(numeric(&d.max), s.max),
                "{what}: max {:?} vs {}",
                d.max,
                s.max
            );
            assert_eq!(d.unit, s.unit, "{what}: unit");
            let receiver = match spec.sender {
                protocol::Node::Ctrl => "IONODE",
                protocol::Node::IoNode => "CTRL",
            };
            assert_eq!(d.receivers, [receiver], "{what}: receivers");
            signals_checked += 1;
        }
    }
    // 2×5 command + 2×4 sensor + 8 status + 4 stats signals (the layout in docs/protocol.md).
    assert_eq!(signals_checked, 30);
}

#[test]
fn dbc_has_comments_cycle_times_and_state_values() {
    let dbc = load_dbc();
    for spec in MESSAGES {
        let id = MessageId::Standard(spec.id);
        assert!(
            dbc.comments
                .iter()
                .any(|c| matches!(c, Comment::Message { id: i, .. } if *i == id)),
            "{}: no CM_ BO_ comment",
            spec.name
        );
        for s in spec.signals {
            assert!(
                dbc.comments.iter().any(|c| matches!(c,
                    Comment::Signal { message_id, name, .. } if *message_id == id && name == s.name)),
                "{}.{}: no CM_ SG_ comment",
                spec.name,
                s.name
            );
        }
        let cycle = dbc
            .attribute_values_message
            .iter()
            .find(|a| a.name == "GenMsgCycleTime" && a.message_id == id)
            .map(|a| match &a.value {
                AttributeValue::Uint(u) => *u as f64,
                AttributeValue::Int(i) => *i as f64,
                AttributeValue::Double(d) => *d,
                AttributeValue::String(s) => panic!("GenMsgCycleTime is a string {s:?}"),
            });
        // Sensor ≈ 1000/512 ms → 2, status/stats 100 ms, commands event-driven (no cycle).
        assert_eq!(
            cycle,
            spec.cycle_time_ms.map(f64::from),
            "{}: GenMsgCycleTime",
            spec.name
        );
    }
    let state = dbc
        .value_descriptions
        .iter()
        .find_map(|v| match v {
            ValueDescription::Signal {
                message_id,
                name,
                value_descriptions,
            } if *message_id == MessageId::Standard(protocol::ID_NODE_STATUS)
                && name == "state" =>
            {
                Some(value_descriptions)
            }
            _ => None,
        })
        .expect("VAL_ table for NODE_STATUS.state");
    let pairs: Vec<(i64, &str)> = state
        .iter()
        .map(|v| (v.id, v.description.as_str()))
        .collect();
    assert_eq!(pairs, [(0, "idle"), (1, "running"), (2, "fault")]);
}

/// A generic DBC-driven extractor, independent of the codec: Intel byte order, bit by bit.
fn extract_physical(frame: &CanFrame, sig: &can_dbc::Signal) -> f64 {
    let data = frame.data();
    let mut raw: u64 = 0;
    for k in 0..sig.size {
        let bit = sig.start_bit + k;
        let byte = data[(bit / 8) as usize];
        if byte >> (bit % 8) & 1 == 1 {
            raw |= 1 << k;
        }
    }
    let value = if sig.value_type == ValueType::Signed && raw >> (sig.size - 1) & 1 == 1 {
        raw as i64 - (1i64 << sig.size)
    } else {
        raw as i64
    };
    value as f64 * sig.factor + sig.offset
}

/// Expected physical value of every signal of a message, from the codec's own decoding.
fn codec_physical(msg: &Message) -> Vec<(&'static str, f64)> {
    match msg {
        Message::Command(c) => {
            let r = c.to_refs();
            vec![
                ("tick", f64::from(c.tick)),
                ("i_r_ref", r.i_r_ref_volts),
                ("i_s_ref", r.i_s_ref_volts),
                ("drive_enable", f64::from(u8::from(r.enable))),
                ("alive", f64::from(c.alive)),
            ]
        }
        Message::Sensor(s) => {
            let a = s.to_sample();
            vec![
                ("tick", f64::from(s.tick)),
                ("gyro_fine", a.gyro_fine_rad_s),
                ("gyro_coarse", a.gyro_coarse_rad_s),
                ("resolver", a.resolver_rad),
            ]
        }
        Message::Status(st) => vec![
            ("state", f64::from(st.state.raw())),
            ("fault_watchdog", f64::from(u8::from(st.fault_watchdog))),
            ("fault_end_stop", f64::from(u8::from(st.fault_end_stop))),
            ("fault_overrun", f64::from(u8::from(st.fault_overrun))),
            (
                "fault_cmd_rejected",
                f64::from(u8::from(st.fault_cmd_rejected)),
            ),
            ("overrun_count", f64::from(st.overrun_count)),
            ("rejected_count", f64::from(st.rejected_count)),
            ("watchdog_count", f64::from(st.watchdog_count)),
        ],
        Message::Stats(s) => vec![
            ("sensor_drops", f64::from(s.sensor_drops)),
            ("garbage_bytes", f64::from(s.garbage_bytes)),
            ("lockstep_timeouts", f64::from(s.lockstep_timeouts)),
            ("commands_received", f64::from(s.commands_received)),
        ],
    }
}

/// Messages with distinctive values in every signal, extremes included (sign bits, MSBs).
fn sample_messages() -> Vec<Message> {
    let mut v = Vec::new();
    for (i, axis) in Axis::ALL.into_iter().enumerate() {
        let i = i as i16;
        for (r, s, tick, alive, enable) in [
            (12345, -23456, 0xBEEF, 0xA5, true),
            (i16::MIN, i16::MAX, 0xFFFF, 0xFF, false),
        ] {
            v.push(Message::Command(CommandFrame {
                axis,
                tick: tick - i as u16,
                i_r_ref_raw: r + i,
                i_s_ref_raw: s - i,
                enable,
                alive,
            }));
        }
        for (f, c, res, tick) in [(-32768, 32767, 0xFFFF, 1), (1234, -4321, 0x8001, 0x7FFF)] {
            v.push(Message::Sensor(SensorFrame {
                axis,
                tick: tick + i as u16,
                gyro_fine_raw: f,
                gyro_coarse_raw: c,
                resolver_raw: res,
            }));
        }
    }
    v.push(Message::Status(NodeStatus {
        state: hal::NodeState::from_raw(2),
        fault_watchdog: true,
        fault_end_stop: false,
        fault_overrun: true,
        fault_cmd_rejected: true,
        overrun_count: 0x1234,
        rejected_count: 0xFFFF,
        watchdog_count: 0x8000,
    }));
    v.push(Message::Status(NodeStatus {
        state: hal::NodeState::from_raw(1),
        fault_end_stop: true,
        ..Default::default()
    }));
    v.push(Message::Stats(StatsFrame {
        sensor_drops: 1,
        garbage_bytes: 0xFFFF,
        lockstep_timeouts: 0x8001,
        commands_received: 0x7FFE,
    }));
    v
}

#[test]
fn codec_bytes_decode_identically_with_a_generic_dbc_extractor() {
    let dbc = load_dbc();
    let mut checked = 0;
    for msg in sample_messages() {
        let frame = protocol::encode(&msg);
        let m = dbc_message(&dbc, frame.id());
        assert_eq!(frame.dlc() as u64, m.size);
        for (name, want) in codec_physical(&msg) {
            let sig = m
                .signals
                .iter()
                .find(|s| s.name == name)
                .expect("signal in DBC");
            let got = extract_physical(&frame, sig);
            // Same raw count times the same factor: equal to rounding of the factor text.
            assert!(
                (got - want).abs() <= 1e-12 * want.abs().max(1.0),
                "{}.{name}",
                m.name
            );
            checked += 1;
        }
        // Bits not covered by any DBC signal (the reserved bits) are zero on the wire.
        let covered: u64 = m.signals.iter().fold(0, |acc, s| {
            acc | (((1u128 << s.size) - 1) as u64) << s.start_bit
        });
        let payload = u64::from_le_bytes(frame.data().try_into().expect("8 bytes"));
        assert_eq!(payload & !covered, 0, "{}: reserved bits set", m.name);
    }
    assert_eq!(checked, 4 * 5 + 4 * 4 + 2 * 8 + 4);
}

fn python() -> String {
    std::env::var("EODTUNE_PYTHON").unwrap_or_else(|_| "python3".to_string())
}

fn require_python_peers(py: &str) {
    let out = Command::new(py)
        .args(["-c", "import cantools, can"])
        .output()
        .unwrap_or_else(|e| panic!("cannot run {py} ({e}); set EODTUNE_PYTHON or install python3"));
    assert!(
        out.status.success(),
        "{py} cannot import cantools/python-can: run `pip install -r ci/requirements.txt` \
         (stderr: {})",
        String::from_utf8_lossy(&out.stderr)
    );
}

fn json_num(x: f64) -> String {
    // Rust's shortest round-trip float formatting is valid JSON for finite values.
    format!("{x:?}")
}

#[test]
fn cantools_decodes_our_candump_log_to_the_physical_values_we_encoded() {
    let py = python();
    require_python_peers(&py);
    let dir = tempfile::tempdir().expect("tempdir");
    let log_path = dir.path().join("frames.log");
    let json_path = dir.path().join("frames.log.json");

    // Physical values chosen in range (not on the saturated +full-scale count), so cantools
    // must get them back within half an LSB of the DBC factor.
    let mut log = String::new();
    let mut entries = Vec::new();
    let mut t = 1_700_000_000.0_f64;
    let mut push = |msg: Message, signals: Vec<(&str, f64)>, log: &mut String| {
        let frame = protocol::encode(&msg);
        let hex: String = frame.data().iter().map(|b| format!("{b:02X}")).collect();
        log.push_str(&format!("({t:.6}) can0 {:03X}#{hex}\n", frame.id()));
        t += 1.0 / 512.0;
        let sigs: Vec<String> = signals
            .iter()
            .map(|(n, v)| format!("\"{n}\": {}", json_num(*v)))
            .collect();
        entries.push(format!(
            "{{\"message\": \"{}\", \"signals\": {{{}}}}}",
            msg.name(),
            sigs.join(", ")
        ));
    };
    for (k, axis) in Axis::ALL.into_iter().enumerate() {
        let k = k as f64;
        for (fine, coarse, angle) in [
            (0.123_456, -1.987_654, 0.5),
            (-0.649_99, 2.599_9, 6.2),
            (0.0, 0.0, 3.0),
        ] {
            let sample = AxisSample {
                gyro_fine_rad_s: fine + 0.01 * k,
                gyro_coarse_rad_s: coarse - 0.02 * k,
                resolver_rad: angle,
            };
            let tick = 40_000 + k as u16;
            push(
                Message::Sensor(SensorFrame::from_sample(axis, tick, &sample)),
                vec![
                    ("tick", f64::from(tick)),
                    ("gyro_fine", sample.gyro_fine_rad_s),
                    ("gyro_coarse", sample.gyro_coarse_rad_s),
                    ("resolver", sample.resolver_rad),
                ],
                &mut log,
            );
        }
        for (r, s, enable) in [(1.234_567, -9.876_543, true), (-10.0, 9.999_5, false)] {
            let refs = PhaseRefs {
                i_r_ref_volts: r + 0.1 * k,
                i_s_ref_volts: s,
                enable,
            };
            let (cmd, clamped) = CommandFrame::from_refs(axis, 7, &refs, 200);
            assert!(!clamped);
            push(
                Message::Command(cmd),
                vec![
                    ("tick", 7.0),
                    ("i_r_ref", refs.i_r_ref_volts),
                    ("i_s_ref", refs.i_s_ref_volts),
                    ("drive_enable", if enable { 1.0 } else { 0.0 }),
                    ("alive", 200.0),
                ],
                &mut log,
            );
        }
    }
    push(
        Message::Status(NodeStatus {
            state: hal::NodeState::from_raw(2),
            fault_watchdog: true,
            watchdog_count: 3,
            overrun_count: 65535,
            ..Default::default()
        }),
        vec![
            ("state", 2.0),
            ("fault_watchdog", 1.0),
            ("fault_end_stop", 0.0),
            ("watchdog_count", 3.0),
            ("overrun_count", 65535.0),
            ("rejected_count", 0.0),
        ],
        &mut log,
    );
    push(
        Message::Stats(StatsFrame {
            sensor_drops: 17,
            garbage_bytes: 4096,
            lockstep_timeouts: 2,
            commands_received: 51_200,
        }),
        vec![
            ("sensor_drops", 17.0),
            ("garbage_bytes", 4096.0),
            ("lockstep_timeouts", 2.0),
            ("commands_received", 51_200.0),
        ],
        &mut log,
    );
    let frames = entries.len();
    std::fs::write(&log_path, log).expect("write log");
    std::fs::write(
        &json_path,
        format!("{{\"frames\": [\n{}\n]}}\n", entries.join(",\n")),
    )
    .expect("write json");

    let script = repo_root().join("ci/py/dbc_check.py");
    let out = Command::new(&py)
        .arg(&script)
        .arg(&log_path)
        .arg(&json_path)
        .arg("--dbc")
        .arg(repo_root().join("docs/protocol.dbc"))
        .output()
        .expect("run dbc_check.py");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "dbc_check.py failed ({}):\n{stdout}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains(&format!("OK: {frames} frames")), "{stdout}");

    // The checker is not vacuous: one value off by 1 LSB of `i_r_ref` (3.05e-4 V) must fail.
    let json = std::fs::read_to_string(&json_path).expect("read json");
    let tampered = json.replacen("\"i_r_ref\": 1.234567", "\"i_r_ref\": 1.2348722", 1);
    assert_ne!(
        json, tampered,
        "test data changed: update the tampered value"
    );
    std::fs::write(&json_path, tampered).expect("write json");
    let out = Command::new(&py)
        .arg(&script)
        .arg(&log_path)
        .arg(&json_path)
        .output()
        .expect("run dbc_check.py");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(1),
        "a wrong value must fail:\n{stdout}"
    );
    assert!(stdout.contains("CMD_AZ.i_r_ref"), "{stdout}");
}
