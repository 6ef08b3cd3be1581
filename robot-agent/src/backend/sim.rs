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
}

impl SimBackend {
    pub fn new(sim: Simulator) -> Self {
        SimBackend {
            sim: SimHandle(Arc::new(Mutex::new(sim))),
            samples_sent: 0,
            commands_received: 0,
        }
    }

    pub fn handle(&self) -> SimHandle {
        self.sim.clone()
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
        // Sample instants are multiples of the period; never run ahead of `now`.
        while sim.time_s() + period <= now.as_secs_f64() + 1e-9 {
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
