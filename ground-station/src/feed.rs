//! One live client's view of the fleet feed (`/ws`, `/robots/{id}/ws`, Foxglove): events
//! first, from their own lane; states at the client's own rate if it asked for one
//! (`?hz=N`: per robot, the latest state wins); what it lost, counted in the metrics.

use crate::fleet::{Fleet, Frame, Lanes};
use crate::metrics::{DropReason, Endpoint, StationMetrics};
use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::sync::Arc;
use std::time::Duration;
use tokio::sync::broadcast::error::RecvError;
use tokio::time::{Interval, MissedTickBehavior};

/// The highest per-client state rate a client may ask for (the agents publish at most
/// 1 kHz).
pub const MAX_HZ: f64 = 1000.0;

/// What a client gets next.
#[derive(Debug)]
pub enum Next {
    Frame(Frame),
    /// States this client lost because it read too slowly.
    StatesLost(u64),
    /// Its event lane overflowed: the client must be closed, not lose events silently.
    EventsOverflowed(u64),
    /// The fleet is gone (the station stops).
    Closed,
}

/// Why a `?hz=` cannot be a feed's rate (said after the parameter's name).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum HzError {
    #[error("must be a number of states per second, got {0:?}")]
    NotANumber(String),
    #[error("must be above 0 and at most {MAX_HZ}, got {0}")]
    OutOfRange(String),
}

/// A `?hz=N` that is a number in (0, [`MAX_HZ`]].
pub fn parse_hz(text: &str) -> Result<f64, HzError> {
    let hz: f64 = text
        .trim()
        .parse()
        .map_err(|_| HzError::NotANumber(text.to_owned()))?;
    if hz.is_finite() && hz > 0.0 && hz <= MAX_HZ {
        Ok(hz)
    } else {
        Err(HzError::OutOfRange(text.to_owned()))
    }
}

/// At most one state per robot per period: a newer state replaces the one waiting.
#[derive(Debug)]
struct Throttle {
    tick: Interval,
    /// Bounded by the fleet's table: frames only come from robots it holds.
    waiting: BTreeMap<Arc<str>, Frame>,
}

/// A client's feed. See the module doc.
#[derive(Debug)]
pub struct ClientFeed {
    lanes: Lanes,
    /// The robots this client follows; `None` for all.
    only: Option<BTreeSet<Arc<str>>>,
    throttle: Option<Throttle>,
    due: VecDeque<Frame>,
    metrics: Arc<StationMetrics>,
    endpoint: Endpoint,
}

impl ClientFeed {
    /// Follows `fleet` from now on, only the robots `only` names if given, at most `hz`
    /// states per robot and second if given.
    pub fn new(
        fleet: &Fleet,
        only: Option<&[String]>,
        hz: Option<f64>,
        metrics: Arc<StationMetrics>,
        endpoint: Endpoint,
    ) -> ClientFeed {
        let throttle = hz.map(|hz| {
            let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / hz));
            tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
            Throttle {
                tick,
                waiting: BTreeMap::new(),
            }
        });
        ClientFeed {
            lanes: fleet.subscribe(),
            only: only.map(|ids| ids.iter().map(|id| Arc::from(id.as_str())).collect()),
            throttle,
            due: VecDeque::new(),
            metrics,
            endpoint,
        }
    }

    /// The next thing to send. Cancel-safe: a frame is never lost by dropping the call.
    pub async fn next(&mut self) -> Next {
        let ClientFeed {
            lanes,
            only,
            throttle,
            due,
            metrics,
            endpoint,
        } = self;
        let wanted = |frame: &Frame| {
            only.as_ref()
                .is_none_or(|ids| ids.contains(&frame.robot_id))
        };
        loop {
            if let Some(frame) = due.pop_front() {
                return Next::Frame(frame);
            }
            let tick = async {
                match throttle.as_mut() {
                    Some(throttle) => {
                        throttle.tick.tick().await;
                        Some(throttle)
                    }
                    None => std::future::pending().await,
                }
            };
            tokio::select! {
                biased;
                event = lanes.events.recv() => match event {
                    Ok(frame) if wanted(&frame) => return Next::Frame(frame),
                    Ok(_) => {}
                    Err(RecvError::Lagged(lost)) => return Next::EventsOverflowed(lost),
                    Err(RecvError::Closed) => return Next::Closed,
                },
                Some(throttle) = tick => {
                    due.extend(std::mem::take(&mut throttle.waiting).into_values());
                }
                state = lanes.states.recv() => match state {
                    Ok(frame) if wanted(&frame) => match throttle.as_mut() {
                        None => return Next::Frame(frame),
                        Some(throttle) => {
                            // A newer state replaces the one waiting: latest wins.
                            if throttle.waiting.insert(frame.robot_id.clone(), frame).is_some() {
                                metrics.frames_dropped(*endpoint, DropReason::Throttled, 1);
                            }
                        }
                    },
                    Ok(_) => {}
                    Err(RecvError::Lagged(lost)) => {
                        metrics.frames_dropped(*endpoint, DropReason::SlowClient, lost);
                        return Next::StatesLost(lost);
                    }
                    Err(RecvError::Closed) => return Next::Closed,
                },
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_outside_the_range_are_refused_with_a_reason() {
        assert_eq!(parse_hz("5"), Ok(5.0));
        assert_eq!(parse_hz("0.5"), Ok(0.5));
        for bad in ["0", "-1", "1001", "NaN", "inf"] {
            assert_eq!(parse_hz(bad), Err(HzError::OutOfRange(bad.into())));
        }
        for bad in ["fast", ""] {
            assert_eq!(parse_hz(bad), Err(HzError::NotANumber(bad.into())));
        }
        // Said after the parameter's name, which it does not repeat.
        let said = parse_hz("fast").unwrap_err().to_string();
        assert_eq!(said, r#"must be a number of states per second, got "fast""#);
    }

    #[tokio::test(start_paused = true)]
    async fn a_throttled_client_gets_the_latest_state_per_period_and_every_event() {
        let fleet = Fleet::default();
        fleet.set_online("r1", true);
        let metrics = Arc::new(StationMetrics::default());
        let mut feed = ClientFeed::new(&fleet, None, Some(5.0), metrics, Endpoint::WebSocket);
        // First tick of an interval fires at once: let it pass with nothing waiting.
        tokio::time::advance(Duration::from_millis(1)).await;
        for seq in 0..10 {
            fleet.update_state(
                "r1",
                proto::State {
                    seq,
                    ..proto::State::default()
                },
                seq,
            );
        }
        fleet.push_event(
            "r1",
            proto::Event {
                t_ns: 0,
                kind: proto::EventKind::Fault,
                level: proto::Level::Error,
                mode: proto::Mode::Fault,
                message: "x".into(),
            },
            10,
        );
        let mut got = Vec::new();
        for _ in 0..2 {
            match tokio::time::timeout(Duration::from_secs(1), feed.next()).await {
                Ok(Next::Frame(frame)) => got.push(frame.json.to_string()),
                other => panic!("{other:?}"),
            }
        }
        // The event does not wait for the throttle; of ten states only the last is sent.
        assert!(got[0].contains("\"type\":\"event\""), "{}", got[0]);
        assert!(got[1].contains("\"seq\":9"), "{}", got[1]);
    }

    /// The feed's next item, under a timeout: a feed that never delivers fails the test
    /// rather than hang it.
    async fn next(feed: &mut ClientFeed) -> Next {
        tokio::time::timeout(Duration::from_secs(5), feed.next())
            .await
            .expect("the feed delivered nothing within 5 s")
    }

    #[tokio::test]
    async fn states_are_lost_first_and_an_event_overflow_is_reported_not_hidden() {
        let fleet = Fleet::default();
        fleet.set_online("r1", true);
        let metrics = Arc::new(StationMetrics::default());
        let mut feed = ClientFeed::new(&fleet, None, None, metrics, Endpoint::Foxglove);
        for _ in 0..crate::fleet::FEED_CAPACITY + 10 {
            fleet.update_state("r1", proto::State::default(), 0);
        }
        let event = |n: usize| proto::Event {
            t_ns: n as u64,
            kind: proto::EventKind::ModeChanged,
            level: proto::Level::Info,
            mode: proto::Mode::Idle,
            message: String::new(),
        };
        fleet.push_event("r1", event(0), 0);
        // The event comes first, then the news that states were lost.
        assert!(
            matches!(next(&mut feed).await, Next::Frame(f) if f.kind == crate::fleet::FrameKind::Event)
        );
        assert!(matches!(next(&mut feed).await, Next::StatesLost(10)));
        for n in 0..crate::fleet::EVENT_LANE_CAPACITY + 1 {
            fleet.push_event("r1", event(n), n as u64);
        }
        assert!(matches!(next(&mut feed).await, Next::EventsOverflowed(1)));
    }
}
