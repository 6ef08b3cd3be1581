//! Every decoder of outside bytes, fed arbitrary bytes: an error or a value, never a
//! panic. Each property runs `PROPTEST_CASES` cases (256 by default); the long run is
//! `cargo test --release -p proto --test fuzz -- --ignored` (1,000,000 cases each).
#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use proto::frame::{encode_frame, FrameDecoder, MAX_FRAME};
use proto::serial::{BoardMessage, HostMessage};
use proto::{
    decode, Ack, ActuatorCommand, Command, Event, Heartbeat, RobotInfo, SensorSample, State,
};

/// Decodes `bytes` as every Zenoh payload and serial message type.
fn decode_everything(bytes: &[u8]) {
    let _ = decode::<State>(bytes);
    let _ = decode::<Event>(bytes);
    let _ = decode::<Command>(bytes);
    let _ = decode::<Ack>(bytes);
    let _ = decode::<Heartbeat>(bytes);
    let _ = decode::<RobotInfo>(bytes).map(|info| info.is_plausible());
    let _ = decode::<SensorSample>(bytes);
    let _ = decode::<ActuatorCommand>(bytes);
    let _ = decode::<HostMessage>(bytes);
    let _ = decode::<BoardMessage>(bytes);
}

/// Feeds `bytes` to both ends' frame decoders in `split`-byte pieces; returns how many
/// messages came out (they must be checkable like any sample).
fn feed_frames(bytes: &[u8], split: usize) -> usize {
    let mut board_side = FrameDecoder::default();
    let mut host_side = FrameDecoder::default();
    let mut messages = 0;
    for piece in bytes.chunks(split.max(1)) {
        board_side.feed(piece, |_: HostMessage| messages += 1);
        host_side.feed(piece, |message: BoardMessage| {
            if let BoardMessage::Sample { sample, .. } = message {
                let _ = sample.check();
            }
            messages += 1;
        });
    }
    messages
}

/// Garbage around a valid frame still lets the frame through.
fn valid_frame_survives(prefix: &[u8], suffix: &[u8]) -> bool {
    let mut frame = [0u8; MAX_FRAME];
    let message = HostMessage::Stop { seq: 7 };
    let encoded = encode_frame(&message, &mut frame).unwrap();
    let mut stream = prefix.to_vec();
    stream.push(0); // a frame delimiter ends whatever the garbage was
    stream.extend_from_slice(encoded);
    stream.extend_from_slice(suffix);
    let mut decoder = FrameDecoder::default();
    let mut seen = false;
    decoder.feed(&stream, |m: HostMessage| seen |= m == message);
    seen
}

proptest! {
    #[test]
    fn payloads_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        decode_everything(&bytes);
    }

    #[test]
    fn serial_streams_never_panic(
        bytes in proptest::collection::vec(any::<u8>(), 0..2048),
        split in 1usize..64,
    ) {
        feed_frames(&bytes, split);
    }

    #[test]
    fn a_frame_survives_the_garbage_around_it(
        prefix in proptest::collection::vec(any::<u8>(), 0..256),
        suffix in proptest::collection::vec(any::<u8>(), 0..256),
    ) {
        prop_assert!(valid_frame_survives(&prefix, &suffix));
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1_000_000, ..ProptestConfig::default() })]

    #[test]
    #[ignore = "long run: cargo test --release -p proto --test fuzz -- --ignored"]
    fn long_run_payloads_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        decode_everything(&bytes);
    }

    #[test]
    #[ignore = "long run: cargo test --release -p proto --test fuzz -- --ignored"]
    fn long_run_serial_streams_never_panic(
        bytes in proptest::collection::vec(any::<u8>(), 0..2048),
        split in 1usize..64,
    ) {
        feed_frames(&bytes, split);
    }
}
