//! The simulator as a backend: it advances in 2 ms sample periods up to whatever `now`
//! the caller passes, so the same code runs in real time (now from a monotonic clock) or
//! on a virtual clock (now from a test).

use super::{Backend, BackendError, BackendKind, Health};
use proto::{ActuatorCommand, SensorSample};
use sim_backend::Simulator;
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Duration;

/// The board's sample period (500 Hz).
pub const SAMPLE_PERIOD: Duration = Duration::from_millis(2);

/// The most simulated time one read catches up (500 samples). A simulation further
/// behind its clock (its process kept off the cores for seconds, or suspended) pauses
/// its world for the rest, as a simulator below real time does: otherwise one tick
/// would simulate, and hold in memory, every sample since, an hour's after a suspend.
pub const MAX_CATCH_UP: Duration = Duration::from_secs(1);

/// Shared access to the simulated robot, for tests and demos that change the world
/// (surface, payload, load) under a running controller.
#[derive(Debug, Clone)]
pub struct SimHandle(Arc<Mutex<Simulator>>);

impl SimHandle {
    /// Locks the simulator; a poisoned lock (a panic elsewhere) still yields the state.
    pub fn lock(&self) -> MutexGuard<'_, Simulator> {
        self.0
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

/// The in-process simulator behind the backend interface.
#[derive(Debug)]
pub struct SimBackend {
    sim: SimHandle,
    samples_sent: u64,
    commands_received: u64,
    /// How long the simulated world has been paused, its clock behind the caller's.
    paused: Duration,
}

impl SimBackend {
    pub fn new(sim: Simulator) -> Self {
        SimBackend {
            sim: SimHandle(Arc::new(Mutex::new(sim))),
            samples_sent: 0,
            commands_received: 0,
            paused: Duration::ZERO,
        }
    }

    pub fn handle(&self) -> SimHandle {
        self.sim.clone()
    }

    /// How long the simulated world has been paused so far (`MAX_CATCH_UP`).
    pub fn paused(&self) -> Duration {
        self.paused
    }
}

impl Backend for SimBackend {
    fn kind(&self) -> BackendKind {
        BackendKind::Sim
    }

    fn apply(&mut self, command: &ActuatorCommand) -> Result<(), BackendError> {
        self.commands_received += 1;
        self.sim.lock().apply(command);
        Ok(())
    }

    fn read(&mut self, now: Duration, out: &mut Vec<SensorSample>) -> Result<(), BackendError> {
        let period = SAMPLE_PERIOD.as_secs_f64();
        let mut sim = self.sim.lock();
        let behind = now.saturating_sub(self.paused).as_secs_f64() - sim.time_s();
        if behind > MAX_CATCH_UP.as_secs_f64() {
            self.paused += Duration::from_secs_f64(behind - MAX_CATCH_UP.as_secs_f64());
        }
        let world_now = now.saturating_sub(self.paused).as_secs_f64();
        // Sample instants are multiples of the period; never run ahead of `now`.
        while sim.time_s() + period <= world_now + 1e-9 {
            sim.advance(period);
            out.push(sim.sample());
            self.samples_sent += 1;
        }
        Ok(())
    }

    fn health(&self) -> Health {
        Health {
            connected: true,
            fault: None,
            frames_received: self.commands_received,
            frames_sent: self.samples_sent,
            crc_errors: 0,
            resyncs: 0,
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use sim_backend::SimConfig;

    fn samples_until(backend: &mut SimBackend, now: Duration) -> Vec<SensorSample> {
        let mut out = Vec::new();
        backend.read(now, &mut out).unwrap();
        out
    }

    #[test]
    fn a_read_far_behind_its_clock_catches_up_a_second_and_pauses_the_world_for_the_rest() {
        let mut backend = SimBackend::new(Simulator::new(SimConfig::default()).unwrap());
        assert_eq!(
            samples_until(&mut backend, Duration::from_millis(100)).len(),
            50
        );
        // The next read 100 s later (the process held off its cores, or suspended).
        // Until 2026-12-24 it returned all 50,000 samples since.
        let caught_up = samples_until(&mut backend, Duration::from_secs(100));
        let most = (MAX_CATCH_UP.as_millis() / SAMPLE_PERIOD.as_millis()) as usize;
        assert!(
            (most - 1..=most + 1).contains(&caught_up.len()),
            "{} samples",
            caught_up.len()
        );
        // The world paused: its samples run on from where it was, 2 ms apart.
        let period_ns = SAMPLE_PERIOD.as_nanos() as u64;
        assert_eq!(caught_up[0].t_ns, 100_000_000 + period_ns);
        assert!(caught_up
            .windows(2)
            .all(|pair| pair[1].t_ns - pair[0].t_ns == period_ns));
        assert!(
            (backend.paused().as_secs_f64() - 98.9).abs() < 0.01,
            "{:?}",
            backend.paused()
        );
        // And from then on it keeps time again.
        let next = samples_until(&mut backend, Duration::from_millis(100_020));
        assert_eq!(next.len(), 10);
    }
}
