//! The serial framing: golden bytes, and robustness against noise and bit flips.
#![allow(clippy::unwrap_used)]

use proto::frame::{encode_frame, FrameDecoder, MAX_FRAME};
use proto::serial::{BoardMessage, HostMessage};
use proto::{ActuatorCommand, ClutchMode, SensorSample};

fn frame(message: &HostMessage) -> Vec<u8> {
    let mut out = [0u8; MAX_FRAME];
    encode_frame(message, &mut out).unwrap().to_vec()
}

fn decode_all(bytes: &[u8]) -> (Vec<HostMessage>, FrameDecoder) {
    let mut decoder = FrameDecoder::default();
    let mut messages = Vec::new();
    decoder.feed(bytes, |m: HostMessage| messages.push(m));
    (messages, decoder)
}

fn drive(seq: u32) -> HostMessage {
    HostMessage::Drive {
        seq,
        ttl_ms: 100,
        command: ActuatorCommand {
            rotor_speed_hz: 12.5,
            clutch: ClutchMode::Forward,
        },
    }
}

#[test]
fn golden_frames_as_documented() {
    // docs/serial-protocol.md, "Example frames" (computed there by an independent
    // implementation of CRC-16/XMODEM and COBS).
    assert_eq!(
        frame(&HostMessage::Hello {
            protocol_version: 1
        }),
        [0x00, 0x01, 0x04, 0x01, 0x21, 0x10, 0x00]
    );
    assert_eq!(
        frame(&drive(1)),
        [0x00, 0x04, 0x01, 0x01, 0x64, 0x01, 0x03, 0x48, 0x41, 0x03, 0xFA, 0x2C, 0x00]
    );
    assert_eq!(
        frame(&HostMessage::Stop { seq: 5 }),
        [0x00, 0x05, 0x02, 0x05, 0xC7, 0x36, 0x00]
    );
    let mut out = [0u8; MAX_FRAME];
    let ack = BoardMessage::HelloAck {
        protocol_version: 1,
        sample_rate_hz: 500,
    };
    assert_eq!(
        encode_frame(&ack, &mut out).unwrap(),
        [0x00, 0x01, 0x06, 0x01, 0xF4, 0x03, 0x56, 0xD8, 0x00]
    );
    let fault = BoardMessage::Fault {
        code: proto::serial::FaultCode::WatchdogExpired,
    };
    assert_eq!(
        encode_frame(&fault, &mut out).unwrap(),
        [0x00, 0x02, 0x02, 0x03, 0x62, 0x66, 0x00]
    );
    let sample = BoardMessage::Sample {
        seq: 7,
        command_seq: 1,
        sample: SensorSample::default(),
    };
    let bytes = encode_frame(&sample, &mut out).unwrap();
    let mut decoder = FrameDecoder::default();
    let mut got = None;
    decoder.feed(bytes, |m: BoardMessage| got = Some(m));
    assert_eq!(got, Some(sample));
}

#[test]
fn noise_is_never_taken_for_a_frame_and_frames_after_it_decode() {
    // A fixed seed: the outcome is reproducible, not a matter of luck per run.
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 24) as u8
    };
    let noise: Vec<u8> = (0..100_000).map(|_| next()).collect();
    let (messages, decoder) = decode_all(&noise);
    assert!(messages.is_empty(), "noise decoded as {messages:?}");
    assert!(decoder.stats().resyncs > 100);

    // Valid frames between bursts of noise all come through.
    let mut stream = Vec::new();
    for (i, chunk) in noise.chunks(1000).enumerate() {
        stream.extend_from_slice(chunk);
        stream.extend(frame(&drive(i as u32)));
    }
    let (messages, decoder) = decode_all(&stream);
    assert_eq!(messages, (0..100).map(drive).collect::<Vec<_>>());
    assert_eq!(decoder.stats().frames, 100);
}

#[test]
fn every_single_bit_flip_is_rejected_and_the_next_frame_decodes() {
    for message in [
        drive(42),
        HostMessage::Hello {
            protocol_version: 1,
        },
        HostMessage::Stop { seq: 9 },
    ] {
        let good = frame(&message);
        for bit in 0..good.len() * 8 {
            let mut flipped = good.clone();
            flipped[bit / 8] ^= 1 << (bit % 8);
            let mut stream = flipped;
            stream.extend(frame(&drive(7)));
            let (messages, _) = decode_all(&stream);
            assert_eq!(
                messages.last(),
                Some(&drive(7)),
                "bit {bit} of {message:?}: the next frame was lost"
            );
            assert!(
                messages.len() == 1 || messages[0] == message,
                "bit {bit} of {message:?} accepted as {:?}",
                messages[0]
            );
        }
    }
}

#[test]
fn frames_longer_than_the_buffer_are_dropped_without_growing() {
    let mut stream = vec![0x11u8; 10 * MAX_FRAME];
    stream.push(0);
    stream.extend(frame(&drive(3)));
    let (messages, decoder) = decode_all(&stream);
    assert_eq!(messages, [drive(3)]);
    assert_eq!(decoder.stats().malformed, 1);
}

#[test]
fn each_kind_of_bad_frame_is_counted_once() {
    let mut stream = vec![0x11u8; MAX_FRAME + 1]; // longer than the buffer
    stream.push(0);
    // `Stop { seq: 5 }` (the golden frame above) with its CRC's high byte changed.
    stream.extend([0x00, 0x05, 0x02, 0x05, 0xC7, 0x37, 0x00]);
    // A COBS code announcing eight bytes where one follows.
    stream.extend([0x00, 0x09, 0x01, 0x00]);
    stream.extend(frame(&drive(1)));
    let (messages, decoder) = decode_all(&stream);
    assert_eq!(messages, [drive(1)]);
    assert_eq!(
        decoder.stats(),
        proto::frame::DecoderStats {
            frames: 1,
            crc_errors: 1,
            malformed: 2,
            resyncs: 3,
        }
    );
}

#[test]
fn the_shortest_frame_carries_one_byte() {
    let mut out = [0u8; MAX_FRAME];
    let one = encode_frame(&7u8, &mut out).unwrap().to_vec();
    let mut decoder = FrameDecoder::default();
    let mut got = Vec::new();
    decoder.feed(&one, |m: u8| got.push(m));
    assert_eq!(got, [7]);

    // An empty message leaves nothing but the CRC: not a frame.
    let empty = encode_frame(&(), &mut out).unwrap().to_vec();
    decoder.feed(&empty, |(): ()| panic!("an empty frame decoded"));
    assert_eq!(decoder.stats().malformed, 1);
}

#[test]
fn the_largest_message_fills_max_frame_exactly() {
    let largest = ([0xABu8; 32], [0xCDu8; 32], [0xEFu8; 32]);
    let mut raw = [0u8; 128];
    assert_eq!(
        postcard::to_slice(&largest, &mut raw).unwrap().len(),
        proto::frame::MAX_MESSAGE
    );
    let mut out = [0u8; MAX_FRAME];
    let bytes = encode_frame(&largest, &mut out).unwrap().to_vec();
    assert_eq!(bytes.len(), MAX_FRAME, "MAX_FRAME is not the largest frame");
    let mut decoder = FrameDecoder::default();
    let mut got = None;
    decoder.feed(&bytes, |m: ([u8; 32], [u8; 32], [u8; 32])| got = Some(m));
    assert_eq!(got, Some(largest));

    let one_more = (largest, 1u8);
    assert_eq!(
        encode_frame(&one_more, &mut out),
        Err(proto::frame::FrameError::TooLong)
    );
}
