//! The BGAPI codec against the worked bytes of devices.md §2.6 (written out here as
//! literals, not produced by the simulator), and the framer on split, merged and bad input.

use wristemg_acquire::bgapi::{
    self, BdAddr, Direction, Event, Framer, Kind, MAX_BUFFER, Packet, cmd, rsp,
};
use wristemg_acquire::myo::gatt;

const MYO: BdAddr = BdAddr([0x11, 0x22, 0x33, 0x44, 0x55, 0x66]);

fn frame_all(dir: Direction, bytes: &[u8]) -> Vec<Packet> {
    let mut f = Framer::new(dir, "test");
    f.push(bytes).unwrap();
    let mut out = Vec::new();
    while let Some(p) = f.next_packet().unwrap() {
        out.push(p);
    }
    assert_eq!(f.pending(), 0, "bytes left over");
    out
}

#[test]
fn host_commands_match_the_spec_bytes() {
    let cases: [(Packet, &[u8]); 8] = [
        (cmd::end_procedure(), &[0x00, 0x00, 0x06, 0x04]),
        (cmd::disconnect(0), &[0x00, 0x01, 0x03, 0x00, 0x00]),
        (cmd::discover(1), &[0x00, 0x01, 0x06, 0x02, 0x01]),
        (
            cmd::connect_direct(MYO, 0, 6, 6, 64, 0),
            &[
                0x00, 0x0F, 0x06, 0x03, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x00, 0x06, 0x00, 0x06,
                0x00, 0x40, 0x00, 0x00, 0x00,
            ],
        ),
        (
            cmd::read_by_handle(0, gatt::FIRMWARE),
            &[0x00, 0x03, 0x04, 0x04, 0x00, 0x17, 0x00],
        ),
        (
            cmd::attribute_write(0, gatt::EMG_CCCD[0], &[0x01, 0x00]),
            &[0x00, 0x06, 0x04, 0x05, 0x00, 0x2C, 0x00, 0x02, 0x01, 0x00],
        ),
        (
            cmd::attribute_write(0, gatt::COMMAND, &[0x01, 0x03, 0x03, 0x01, 0x00]),
            &[
                0x00, 0x09, 0x04, 0x05, 0x00, 0x19, 0x00, 0x05, 0x01, 0x03, 0x03, 0x01, 0x00,
            ],
        ),
        (
            cmd::attribute_write(0, gatt::COMMAND, &[0x09, 0x01, 0x01]),
            &[
                0x00, 0x07, 0x04, 0x05, 0x00, 0x19, 0x00, 0x03, 0x09, 0x01, 0x01,
            ],
        ),
    ];
    for (p, want) in &cases {
        assert_eq!(p.encode(), *want, "{p:?}");
        // And the dongle's side decodes them back.
        assert_eq!(frame_all(Direction::ToDongle, want), vec![p.clone()]);
    }
}

#[test]
fn dongle_packets_decode_as_the_spec_says() {
    // end_procedure while idle: result 0x0181 (wrong state).
    let p = &frame_all(Direction::FromDongle, &[0x00, 0x02, 0x06, 0x04, 0x81, 0x01])[0];
    assert!(p.is(Kind::Command, 6, 4));
    assert_eq!(p.u16_at(0), Some(0x0181));
    assert_eq!(bgapi::error_meaning(0x0181), "device in wrong state");
    // disconnect, not connected.
    let p = &frame_all(
        Direction::FromDongle,
        &[0x00, 0x03, 0x03, 0x00, 0x00, 0x86, 0x01],
    )[0];
    assert_eq!((p.payload[0], p.u16_at(1)), (0, Some(0x0186)));
    assert_eq!(
        p.encode(),
        rsp::conn_result(3, 0, 0, 0x0186).encode(),
        "builder"
    );
    // discover ok.
    let p = &frame_all(Direction::FromDongle, &[0x00, 0x02, 0x06, 0x02, 0x00, 0x00])[0];
    assert_eq!(p.u16_at(0), Some(0));
    // The scan response of §2.6.
    let scan: &[u8] = &[
        0x80, 0x20, 0x06, 0x00, 0xC4, 0x00, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x00, 0xFF, 0x15,
        0x02, 0x01, 0x06, 0x11, 0x06, 0x42, 0x48, 0x12, 0x4A, 0x7F, 0x2C, 0x48, 0x47, 0xB9, 0xDE,
        0x04, 0xA9, 0x01, 0x00, 0x06, 0xD5,
    ];
    let p = &frame_all(Direction::FromDongle, scan)[0];
    match Event::decode(p).unwrap() {
        Event::ScanResponse {
            rssi,
            packet_type,
            sender,
            address_type,
            bond,
            data,
        } => {
            assert_eq!(rssi, -60);
            assert_eq!(packet_type, 0);
            assert_eq!(sender, MYO);
            assert_eq!(sender.to_string(), "66:55:44:33:22:11");
            assert_eq!((address_type, bond), (0, 0xFF));
            assert_eq!(data.len(), 21);
            assert!(gatt::advertises_myo(&data));
            // Another UUID at the end is not a Myo.
            let mut other = data.clone();
            other[20] = 0xD6;
            assert!(!gatt::advertises_myo(&other));
        }
        e => panic!("{e:?}"),
    }
    // connect ok, handle 0: the handle is the last byte.
    let p = &frame_all(
        Direction::FromDongle,
        &[0x00, 0x03, 0x06, 0x03, 0x00, 0x00, 0x00],
    )[0];
    assert_eq!((p.u16_at(0), p.payload.last()), (Some(0), Some(&0)));
    // connection_status.
    let status: &[u8] = &[
        0x80, 0x10, 0x03, 0x00, 0x00, 0x05, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x00, 0x06, 0x00,
        0x40, 0x00, 0x00, 0x00, 0xFF,
    ];
    let p = &frame_all(Direction::FromDongle, status)[0];
    assert_eq!(
        Event::decode(p).unwrap(),
        Event::ConnectionStatus {
            conn: 0,
            flags: 0x05,
            address: MYO,
            interval: 6,
            timeout: 64
        }
    );
    assert_eq!(rsp::connection_status(0, MYO, 6, 64).encode(), status);
    // Read accepted, then the firmware value 1.5.1970 hw 2.
    let fw: &[u8] = &[
        0x00, 0x03, 0x04, 0x04, 0x00, 0x00, 0x00, 0x80, 0x0D, 0x04, 0x05, 0x00, 0x17, 0x00, 0x00,
        0x08, 0x01, 0x00, 0x05, 0x00, 0xB2, 0x07, 0x02, 0x00,
    ];
    let ps = frame_all(Direction::FromDongle, fw);
    assert_eq!(ps.len(), 2, "a response and an event in one read");
    assert!(ps[0].is(Kind::Command, 4, 4));
    match Event::decode(&ps[1]).unwrap() {
        Event::AttributeValue {
            conn: 0,
            handle: 0x17,
            value_type: 0,
            value,
        } => {
            let f = wristemg_acquire::myo::Firmware::decode(&value).unwrap();
            assert_eq!((f.major, f.minor, f.patch, f.hardware_rev), (1, 5, 1970, 2));
        }
        e => panic!("{e:?}"),
    }
    // Write accepted, then procedure_completed for 0x2C.
    let w: &[u8] = &[
        0x00, 0x03, 0x04, 0x05, 0x00, 0x00, 0x00, 0x80, 0x05, 0x04, 0x01, 0x00, 0x00, 0x00, 0x2C,
        0x00,
    ];
    let ps = frame_all(Direction::FromDongle, w);
    assert!(
        ps[0].is(Kind::Command, 4, 5),
        "response (4,5) has byte 0 = 0x00"
    );
    assert_eq!(
        Event::decode(&ps[1]).unwrap(),
        Event::ProcedureCompleted {
            conn: 0,
            result: 0,
            handle: 0x2C
        }
    );
    // EMG notification: header then 16 int8.
    let mut emg = vec![0x80, 0x15, 0x04, 0x05, 0x00, 0x2B, 0x00, 0x01, 0x10];
    emg.extend((0..16u8).map(|i| i.wrapping_mul(17)));
    let p = &frame_all(Direction::FromDongle, &emg)[0];
    assert!(p.is(Kind::Event, 4, 5), "event (4,5) has byte 0 = 0x80");
    match Event::decode(p).unwrap() {
        Event::AttributeValue {
            handle: 0x2B,
            value_type: 1,
            value,
            ..
        } => assert_eq!(value, emg[9..]),
        e => panic!("{e:?}"),
    }
    // IMU notification: 20 bytes.
    let mut imu = vec![0x80, 0x19, 0x04, 0x05, 0x00, 0x1C, 0x00, 0x01, 0x14];
    imu.extend([0u8; 20]);
    assert_eq!(frame_all(Direction::FromDongle, &imu).len(), 1);
    // disconnected, local host.
    let p = &frame_all(
        Direction::FromDongle,
        &[0x80, 0x03, 0x03, 0x04, 0x00, 0x16, 0x02],
    )[0];
    assert_eq!(
        Event::decode(p).unwrap(),
        Event::Disconnected {
            conn: 0,
            reason: 0x0216
        }
    );
    assert_eq!(
        bgapi::error_meaning(0x0216),
        "connection terminated by the local host"
    );
}

/// All the §2.6 dongle bytes back to back.
fn stream() -> Vec<u8> {
    let mut v = vec![0x00, 0x02, 0x06, 0x04, 0x81, 0x01];
    v.extend([0x00, 0x03, 0x03, 0x00, 0x00, 0x86, 0x01]);
    v.extend([0x00, 0x02, 0x06, 0x02, 0x00, 0x00]);
    v.extend([
        0x80, 0x10, 0x03, 0x00, 0x00, 0x05, 0x11, 0x22, 0x33, 0x44, 0x55, 0x66, 0x00, 0x06, 0x00,
        0x40, 0x00, 0x00, 0x00, 0xFF,
    ]);
    v.extend([0x80, 0x15, 0x04, 0x05, 0x00, 0x2B, 0x00, 0x01, 0x10]);
    v.extend(0..16u8);
    v.extend([0x80, 0x03, 0x03, 0x04, 0x00, 0x16, 0x02]);
    v
}

#[test]
fn framer_reassembles_any_split_into_the_same_packets() {
    let bytes = stream();
    let whole = frame_all(Direction::FromDongle, &bytes);
    assert_eq!(whole.len(), 6);
    for chunk in 1..=bytes.len() {
        let mut f = Framer::new(Direction::FromDongle, "test");
        let mut got = Vec::new();
        for piece in bytes.chunks(chunk) {
            f.push(piece).unwrap();
            while let Some(p) = f.next_packet().unwrap() {
                got.push(p);
            }
        }
        assert_eq!(got, whole, "chunks of {chunk}");
        assert_eq!(f.pending(), 0);
    }
}

#[test]
fn framer_rejects_bad_headers_naming_the_bytes_and_resynchronises() {
    // Unknown class 0x5A where an EMG notification was.
    let mut bytes = vec![0x80, 0x15, 0x5A, 0x05, 0x00, 0x2B, 0x00, 0x01, 0x10];
    bytes.extend([0u8; 16]);
    bytes.extend([0x80, 0x03, 0x03, 0x04, 0x00, 0x16, 0x02]);
    let mut f = Framer::new(Direction::FromDongle, "/dev/ttyACM7");
    f.push(&bytes).unwrap();
    let e = f.next_packet().unwrap_err().to_string();
    assert!(e.contains("/dev/ttyACM7"), "{e}");
    assert!(e.contains("80 15 5a 05"), "names the header bytes: {e}");
    assert!(e.contains("unknown class 90"), "{e}");
    // One error for the whole bad run; then the good packet.
    let p = f.next_packet().unwrap().unwrap();
    assert!(p.is(Kind::Event, 3, 4));
    assert_eq!(f.errors(), 1);
    assert_eq!(f.skipped_bytes(), 25);

    // A wrong length for a known message: connection_disconnected with 4 bytes.
    let mut f = Framer::new(Direction::FromDongle, "port");
    f.push(&[0x80, 0x04, 0x03, 0x04, 0, 0, 0, 0]).unwrap();
    let e = f.next_packet().unwrap_err().to_string();
    assert!(
        e.contains("connection_disconnected")
            && e.contains("4-byte payload")
            && e.contains("expected 3"),
        "{e}"
    );
    // Technology bits (a WF121 header) are refused too.
    let mut f = Framer::new(Direction::FromDongle, "port");
    f.push(&[0x08, 0x00, 0x00, 0x01]).unwrap();
    assert!(
        f.next_packet()
            .unwrap_err()
            .to_string()
            .contains("technology 1")
    );
    // An array length that disagrees with the packet length.
    let mut f = Framer::new(Direction::FromDongle, "port");
    f.push(&[0x80, 0x06, 0x04, 0x05, 0, 0x2B, 0, 1, 5, 9])
        .unwrap();
    let e = f.next_packet().unwrap_err().to_string();
    assert!(
        e.contains("array length 5") && e.contains("1 bytes follow"),
        "{e}"
    );
}

#[test]
fn framer_bounds_its_buffer_and_a_long_claim_never_allocates_beyond_it() {
    // A header claiming 2047 bytes of a known array message, then nothing: the framer waits
    // without allocating for the claim, and refuses a reader that never takes packets out.
    let mut f = Framer::new(Direction::FromDongle, "port");
    f.push(&[0x87, 0xFF, 0x06, 0x00]).unwrap();
    assert_eq!(f.next_packet().unwrap(), None);
    let junk = vec![0u8; MAX_BUFFER];
    let e = f.push(&junk).unwrap_err().to_string();
    assert!(e.contains("more than the"), "{e}");
}
