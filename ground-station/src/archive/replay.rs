//! Replaying a mission: its states and events, paced by their receive times at a chosen
//! rate, optionally looped, paused, seeked and stopped while it runs.

use super::mission_file::{MissionFile, Readable};
use super::{ArchiveError, Topic};
use proto::{Event, State};
use std::collections::HashSet;
use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// One message to replay.
#[derive(Debug, Clone, PartialEq)]
pub enum Payload {
    State(State),
    Event(Event),
}

#[derive(Debug, Clone, PartialEq)]
pub struct ReplayMessage {
    /// Receive time relative to the first message of the mission.
    pub offset_ns: u64,
    /// Shared by the robot's messages: no allocation per message.
    pub robot_id: Arc<str>,
    pub payload: Payload,
}

/// How a mission file is expected to end.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ending {
    /// Closed: a record cut short is damage.
    Complete,
    /// Still being recorded: it ends in the middle of a record (the writer's next
    /// chunk), and what comes before is what has been recorded so far.
    Recording,
}

/// Reads the states and events of `path` (of `robot` only, if given), in time order,
/// into memory (~290 bytes each; for tools and tests: the replays read as they play,
/// `replay_stream`); at most `max_messages` of them, or [`ArchiveError::TooLarge`].
/// `ending` says whether a record cut short at the end is damage or the file's next
/// chunk on its way.
pub fn load(
    path: &Path,
    robot: Option<&str>,
    max_messages: usize,
    ending: Ending,
) -> Result<Vec<ReplayMessage>, ArchiveError> {
    let file = MissionFile::open(path)?;
    let mut source = Source::new(file, ending);
    let mut decoder = Decoder::new(robot);
    let mut messages = Vec::new();
    while let Some(message) = source.next(path) {
        let Some(message) = decoder.decode(&message?) else {
            continue;
        };
        if messages.len() == max_messages {
            return Err(ArchiveError::TooLarge {
                path: path.to_owned(),
                limit: max_messages,
                robot: robot.map(str::to_owned),
            });
        }
        messages.push(message);
    }
    messages.sort_by_key(|m| m.offset_ns);
    if messages.is_empty() {
        return Err(ArchiveError::Empty {
            path: path.to_owned(),
            robot: robot.map(str::to_owned),
        });
    }
    Ok(messages)
}

/// A mission file's messages, read as closed (a record cut short is damage) or as being
/// recorded (one cut short is where it ends for now).
pub(super) enum Source {
    Closed(MissionFile),
    Recording(Readable),
}

impl Source {
    pub(super) fn new(file: MissionFile, ending: Ending) -> Source {
        match ending {
            Ending::Complete => Source::Closed(file),
            Ending::Recording => Source::Recording(Readable::new(file)),
        }
    }

    pub(super) fn next(
        &mut self,
        path: &Path,
    ) -> Option<Result<mcap::Message<'static>, ArchiveError>> {
        match self {
            Source::Closed(file) => file
                .next()
                .map(|message| message.map_err(|e| ArchiveError::damaged(path, e))),
            Source::Recording(readable) => readable.next().map(Ok),
        }
    }
}

/// Turns a mission file's messages into what a replay sends: the states and events (of
/// one robot, if asked), timed from the first of them.
pub(super) struct Decoder {
    robot: Option<String>,
    first: Option<u64>,
    /// Shared by each robot's messages: no allocation per message.
    ids: HashSet<Arc<str>>,
}

impl Decoder {
    pub(super) fn new(robot: Option<&str>) -> Decoder {
        Decoder {
            robot: robot.map(str::to_owned),
            first: None,
            ids: HashSet::new(),
        }
    }

    /// A decoder whose offsets count from `first` (a log time), as if it had decoded
    /// that message already: a timeline read from the middle of its mission.
    pub(super) fn starting_at(robot: Option<&str>, first: u64) -> Decoder {
        Decoder {
            first: Some(first),
            ..Decoder::new(robot)
        }
    }

    /// The log time offsets count from, once a message has been decoded.
    pub(super) fn start(&self) -> Option<u64> {
        self.first
    }

    /// `message`'s offset, once the first message has been decoded and set the start;
    /// whether it would be replayed or not (a seek passes over it either way).
    pub(super) fn offset_once_started(&self, message: &mcap::Message<'_>) -> Option<u64> {
        self.first
            .map(|start| message.log_time.saturating_sub(start))
    }

    pub(super) fn decode(&mut self, message: &mcap::Message<'_>) -> Option<ReplayMessage> {
        let (robot_id, topic) = Topic::parse(&message.channel.topic)?;
        // A file can come from anywhere: an id that is not an id (a `*` would publish
        // on every robot's key) is skipped.
        if !proto::keys::is_valid_id(robot_id) {
            return None;
        }
        if self.robot.as_deref().is_some_and(|r| r != robot_id) {
            return None;
        }
        let payload = match topic {
            Topic::Commands | Topic::Markers | Topic::Info => return None,
            Topic::State => Payload::State(serde_json::from_slice::<State>(&message.data).ok()?),
            Topic::Events => {
                let log: serde_json::Value =
                    serde_json::from_slice(&message.data).unwrap_or_default();
                Payload::Event(super::schema::event_from_log(&log, message.publish_time)?)
            }
        };
        let start = *self.first.get_or_insert(message.log_time);
        let robot_id = match self.ids.get(robot_id) {
            Some(id) => id.clone(),
            None => {
                let id: Arc<str> = Arc::from(robot_id);
                self.ids.insert(id.clone());
                id
            }
        };
        Some(ReplayMessage {
            offset_ns: message.log_time.saturating_sub(start),
            robot_id,
            payload,
        })
    }
}

/// Where a replay's messages come from, in time order, read from a cursor.
pub trait Timeline {
    /// The message at the cursor; `None` past the last.
    fn current(&mut self) -> Option<&ReplayMessage>;
    /// The cursor to the next message.
    fn advance(&mut self);
    /// The cursor to the first message at or after `offset_ns`.
    fn seek(&mut self, offset_ns: u64);
}

/// Messages held in memory, as [`load`] gives them (a station's replays).
#[derive(Debug)]
pub struct Loaded<'a> {
    messages: &'a [ReplayMessage],
    index: usize,
}

impl<'a> Loaded<'a> {
    pub fn new(messages: &'a [ReplayMessage]) -> Loaded<'a> {
        Loaded { messages, index: 0 }
    }
}

impl Timeline for Loaded<'_> {
    fn current(&mut self) -> Option<&ReplayMessage> {
        self.messages.get(self.index)
    }

    fn advance(&mut self) {
        self.index += 1;
    }

    fn seek(&mut self, offset_ns: u64) {
        self.index = self.messages.partition_point(|m| m.offset_ns < offset_ns);
    }
}

/// Steers a running replay.
#[derive(Debug, Default)]
pub struct ReplayControl {
    /// Its file has been read: it plays (or waits, paused) from now on.
    loaded: AtomicBool,
    paused: AtomicBool,
    stopped: AtomicBool,
    seek_to_ns: Mutex<Option<u64>>,
    position_ns: AtomicU64,
}

impl ReplayControl {
    pub fn mark_loaded(&self) {
        self.loaded.store(true, Ordering::SeqCst);
    }
    /// Still reading its file.
    pub fn is_loading(&self) -> bool {
        !self.loaded.load(Ordering::SeqCst) && !self.is_stopped()
    }
    pub fn pause(&self) {
        self.paused.store(true, Ordering::SeqCst);
    }
    pub fn resume(&self) {
        self.paused.store(false, Ordering::SeqCst);
    }
    pub fn stop(&self) {
        self.stopped.store(true, Ordering::SeqCst);
    }
    /// Plays on from `offset`, which is its position from now: a paused replay resumes
    /// there (it counted its pace from the last message sent before, and so waited the
    /// gap out after a seek ahead, or sent all at once after one back).
    pub fn seek(&self, offset: Duration) {
        let offset_ns = offset.as_nanos() as u64;
        let mut seek_to = self.seek_to_ns.lock().unwrap_or_else(|p| p.into_inner());
        *seek_to = Some(offset_ns);
        self.position_ns.store(offset_ns, Ordering::SeqCst);
    }
    pub fn is_paused(&self) -> bool {
        self.paused.load(Ordering::SeqCst)
    }
    pub fn is_stopped(&self) -> bool {
        self.stopped.load(Ordering::SeqCst)
    }
    /// Mission time of the last message sent, or of the last seek since.
    pub fn position(&self) -> Duration {
        Duration::from_nanos(self.position_ns.load(Ordering::SeqCst))
    }
}

#[derive(Debug, Clone, Copy)]
pub struct ReplayOptions {
    pub rate: f64,
    pub looped: bool,
    pub start_offset: Duration,
}

/// The shortest round of a looped replay: a state period at 50 Hz.
pub const MIN_ROUND: Duration = Duration::from_millis(20);

/// Sends the messages of `timeline` to `sink` at their pace divided by `rate` until the end (or, looped,
/// until stopped, each round taking at least [`MIN_ROUND`]). Returns the number of
/// messages sent.
pub async fn play(
    timeline: &mut impl Timeline,
    options: ReplayOptions,
    control: &ReplayControl,
    mut sink: impl FnMut(&ReplayMessage),
) -> u64 {
    let rate = options.rate.max(1e-3);
    let start_ns = options.start_offset.as_nanos() as u64;
    timeline.seek(start_ns);
    if timeline.current().is_none() {
        // Nothing at or after the start: nothing to play, looped or not (looping would
        // go back to the same nothing, again and again, never waiting).
        return 0;
    }
    // Where it is, for a pause before the first message is sent to count its pace from.
    control.position_ns.store(start_ns, Ordering::SeqCst);
    let mut anchor = (tokio::time::Instant::now(), start_ns);
    let mut round_started = anchor.0;
    let mut sent = 0;
    loop {
        if control.is_stopped() {
            return sent;
        }
        if let Some(seek) = control
            .seek_to_ns
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
        {
            timeline.seek(seek);
            // Again here: a message sent as the seek came may have overwritten it.
            control.position_ns.store(seek, Ordering::SeqCst);
            anchor = (tokio::time::Instant::now(), seek);
        }
        if control.is_paused() {
            tokio::time::sleep(Duration::from_millis(20)).await;
            let position = control.position_ns.load(Ordering::SeqCst);
            anchor = (tokio::time::Instant::now(), position);
            continue;
        }
        let Some(message) = timeline.current() else {
            if options.looped {
                // A round of no time (one message, or all at one instant) would go
                // round again at once, for ever, never waiting.
                tokio::time::sleep_until(round_started + MIN_ROUND).await;
                timeline.seek(start_ns);
                control.position_ns.store(start_ns, Ordering::SeqCst);
                anchor = (tokio::time::Instant::now(), start_ns);
                round_started = anchor.0;
                continue;
            }
            return sent;
        };
        let due = anchor.0
            + Duration::from_secs_f64(
                message.offset_ns.saturating_sub(anchor.1) as f64 * 1e-9 / rate,
            );
        if due > tokio::time::Instant::now() {
            // Wake at least every 50 ms to notice pause, seek and stop.
            tokio::time::sleep_until(
                due.min(tokio::time::Instant::now() + Duration::from_millis(50)),
            )
            .await;
            continue;
        }
        sink(message);
        control
            .position_ns
            .store(message.offset_ns, Ordering::SeqCst);
        sent += 1;
        timeline.advance();
        if sent % SENT_BEFORE_YIELDING == 0 {
            // Messages all due (a fast rate, a seek back) are sent without waiting; the
            // thread is given back now and then, so that the tasks beside this one on
            // it (a stop among them) do not wait for the whole mission.
            tokio::task::yield_now().await;
        }
    }
}

/// Messages sent in a row, none waited for, before a replay lets other tasks run.
const SENT_BEFORE_YIELDING: u64 = 256;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_replay_is_loading_until_its_file_is_read_or_it_is_stopped() {
        let control = ReplayControl::default();
        assert!(control.is_loading());
        control.mark_loaded();
        assert!(!control.is_loading());
        let given_up = ReplayControl::default();
        given_up.stop();
        assert!(
            !given_up.is_loading(),
            "a stopped replay is finished, not loading"
        );
    }

    fn messages(offsets_ms: &[u64]) -> Vec<ReplayMessage> {
        let robot: Arc<str> = Arc::from("r1");
        offsets_ms
            .iter()
            .map(|ms| ReplayMessage {
                offset_ns: ms * 1_000_000,
                robot_id: robot.clone(),
                payload: Payload::State(State::default()),
            })
            .collect()
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_looped_replay_starting_past_its_end_plays_nothing_and_ends() {
        // The last at 40 ms: the start is past the end.
        let all = messages(&[0, 20, 40]);
        let control = Arc::new(ReplayControl::default());
        let options = ReplayOptions {
            rate: 1.0,
            looped: true,
            start_offset: Duration::from_secs(1),
        };
        let playing = {
            let control = control.clone();
            tokio::spawn(
                async move { play(&mut Loaded::new(&all), options, &control, |_| {}).await },
            )
        };
        // It spun without waiting, so on a thread of its own (a timeout in its task would
        // never fire); the stop ends it if it still runs.
        let ended = tokio::time::timeout(Duration::from_secs(2), playing).await;
        control.stop();
        assert_eq!(ended.expect("still playing").unwrap(), 0);
    }

    #[tokio::test(start_paused = true)]
    async fn a_looped_replay_goes_round_from_its_start_offset() {
        let all = messages(&[0, 20, 40]);
        let control = ReplayControl::default();
        let options = ReplayOptions {
            rate: 1.0,
            looped: true,
            start_offset: Duration::from_millis(10),
        };
        let mut seen = Vec::new();
        let _ = tokio::time::timeout(
            Duration::from_millis(75),
            play(&mut Loaded::new(&all), options, &control, |m| {
                seen.push(m.offset_ns / 1_000_000)
            }),
        )
        .await;
        assert_eq!(seen[..4], [20, 40, 20, 40], "{seen:?}");
    }

    /// `messages` played on a task of their own; its control, the count of messages
    /// sent so far, and the task.
    fn spawn_counting(
        messages: Vec<ReplayMessage>,
        options: ReplayOptions,
    ) -> (
        Arc<ReplayControl>,
        Arc<std::sync::atomic::AtomicU64>,
        tokio::task::JoinHandle<u64>,
    ) {
        let control = Arc::new(ReplayControl::default());
        let sent = Arc::new(std::sync::atomic::AtomicU64::new(0));
        let playing = {
            let (control, sent) = (control.clone(), sent.clone());
            tokio::spawn(async move {
                play(&mut Loaded::new(&messages), options, &control, |_| {
                    sent.fetch_add(1, Ordering::Relaxed);
                })
                .await
            })
        };
        (control, sent, playing)
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn a_looped_replay_of_one_instant_goes_round_at_most_every_min_round() {
        let options = ReplayOptions {
            rate: 1.0,
            looped: true,
            start_offset: Duration::ZERO,
        };
        let (control, sent, playing) = spawn_counting(messages(&[0]), options);
        tokio::time::sleep(Duration::from_millis(200)).await;
        control.stop();
        let _ = tokio::time::timeout(Duration::from_secs(2), playing).await;
        // Ten rounds in 200 ms, a few more on a late timer; without a floor, millions.
        let sent = sent.load(Ordering::Relaxed);
        assert!((1..=12).contains(&sent), "{sent} rounds in 200 ms");
    }

    #[tokio::test(flavor = "current_thread")]
    async fn a_replay_of_messages_all_due_lets_other_tasks_run_meanwhile() {
        let options = ReplayOptions {
            rate: 1000.0,
            looped: false,
            start_offset: Duration::ZERO,
        };
        let (_control, sent, playing) = spawn_counting(messages(&vec![0; 10_000]), options);
        // A task spawned after it, on the same one thread: it runs once the replay gives
        // the thread back.
        let beside = {
            let sent = sent.clone();
            tokio::spawn(async move { sent.load(Ordering::Relaxed) })
        };
        let seen_beside = beside.await.unwrap();
        assert_eq!(playing.await.unwrap(), 10_000);
        assert!(seen_beside < 10_000, "ran only after all {seen_beside}");
    }

    #[tokio::test(start_paused = true)]
    async fn a_seek_while_paused_plays_from_its_offset_at_once_when_resumed() {
        // A state every 10 s of mission time, 0 to 100 s.
        let all = messages(&(0..=10).map(|i| i * 10_000).collect::<Vec<_>>());
        let control = Arc::new(ReplayControl::default());
        let options = ReplayOptions {
            rate: 1.0,
            looped: false,
            start_offset: Duration::ZERO,
        };
        let seen = Arc::new(Mutex::new(Vec::new()));
        let playing = {
            let (control, seen) = (control.clone(), seen.clone());
            tokio::spawn(async move {
                play(&mut Loaded::new(&all), options, &control, |m| {
                    let at = tokio::time::Instant::now();
                    seen.lock().unwrap().push((at, m.offset_ns / 1_000_000_000));
                })
                .await
            })
        };
        // It plays 0 s, then is paused 5 s in; sought ahead to 50 s, then back to 20 s
        // (each shown as its position at once), each resumed a second later.
        tokio::time::sleep(Duration::from_secs(5)).await;
        control.pause();
        tokio::time::sleep(Duration::from_secs(1)).await;
        control.seek(Duration::from_secs(50));
        assert_eq!(control.position(), Duration::from_secs(50));
        tokio::time::sleep(Duration::from_secs(1)).await;
        let resumed = tokio::time::Instant::now();
        control.resume();
        tokio::time::sleep(Duration::from_secs(15)).await;
        control.pause();
        control.seek(Duration::from_secs(20));
        assert_eq!(control.position(), Duration::from_secs(20));
        tokio::time::sleep(Duration::from_secs(1)).await;
        let resumed_back = tokio::time::Instant::now();
        control.resume();
        tokio::time::sleep(Duration::from_secs(15)).await;
        control.stop();
        playing.await.unwrap();
        let seen = seen.lock().unwrap().clone();
        let after = |from: tokio::time::Instant| -> Vec<(u64, u64)> {
            seen.iter()
                .filter(|(at, _)| *at >= from)
                .map(|(at, offset)| ((*at - from).as_millis() as u64 / 100, *offset))
                .take(2)
                .collect()
        };
        // In tenths of a second after resuming: the offset sought at once, the next 10 s on.
        assert_eq!(after(resumed), [(0, 50), (100, 60)], "{seen:?}");
        assert_eq!(after(resumed_back), [(0, 20), (100, 30)], "{seen:?}");
    }

    #[tokio::test(start_paused = true)]
    async fn a_replay_paused_before_it_sends_plays_from_its_start_offset_when_resumed() {
        let all = messages(&(0..=10).map(|i| i * 10_000).collect::<Vec<_>>());
        let control = Arc::new(ReplayControl::default());
        control.pause();
        let options = ReplayOptions {
            rate: 1.0,
            looped: false,
            start_offset: Duration::from_secs(50),
        };
        let first = Arc::new(Mutex::new(None));
        let playing = {
            let (control, first) = (control.clone(), first.clone());
            tokio::spawn(async move {
                play(&mut Loaded::new(&all), options, &control, |m| {
                    let mut first = first.lock().unwrap();
                    first.get_or_insert((tokio::time::Instant::now(), m.offset_ns));
                })
                .await
            })
        };
        tokio::time::sleep(Duration::from_secs(1)).await;
        assert_eq!(control.position(), Duration::from_secs(50));
        let resumed = tokio::time::Instant::now();
        control.resume();
        tokio::time::sleep(Duration::from_secs(5)).await;
        control.stop();
        playing.await.unwrap();
        let (at, offset) = first.lock().unwrap().expect("nothing sent in 5 s");
        assert_eq!(offset, 50_000_000_000);
        assert!(
            at - resumed < Duration::from_millis(100),
            "{:?}",
            at - resumed
        );
    }
}
