//! The resonance controller: drives the eccentric masses just left of the effective
//! resonance, as hard as the ground allows, in the direction and at the speed asked.
//!
//! - The operating point is a target phase: the stroke's lag behind the rotor angle,
//!   measured by lock-in. Speed 1.0 asks for `full_speed_phase_rad` (a little below π/2),
//!   `knee_speed` for `knee_phase_rad`, linearly between; the lag grows monotonically with
//!   frequency through resonance, so the phase loop never has to guess which side it is
//!   on. Below the knee the lag hardly changes with frequency (stick-slip), so there the
//!   speed maps linearly onto frequency, from `min_drive_hz` up to the knee frequency.
//! - The effective resonance (held, rolling, loaded, heavier) is identified continuously
//!   from the readings (see `identify`); it schedules the loop gain and is published.
//! - The back-slip guard keeps a ceiling on the drive frequency while the idler sees the
//!   chassis slide back more than `backslip_limit` of what the wheels roll (`guard`).
//! - At speed 1.0 the phase target is a first guess that the extremum seeker moves
//!   towards the fastest drive, the cheaper one where two are as fast (`seek`).
//! - Reversing stops the rotor, waits for standstill, switches the clutches, restarts.
//! - Set-points stay within the motor's speed limit, ramp at `ramp_hz_per_s`, and stop
//!   rising while the motor lags or runs at its power limit.

mod carried;
mod config;
mod fence;
mod goal;
mod guard;
mod identify;
mod lighter;
mod lockin;
mod seek;
mod slip;

pub use config::ControllerConfig;
pub use fence::TravelLimits;
pub use goal::ActiveGoal;
pub use guard::{BackslipGuard, GuardStep};
pub use identify::{Identifier, Resonance};
pub use lockin::LockIn;
pub use seek::Seeker;
pub use slip::SlipMonitor;

use crate::backend::Backend;
use proto::{
    ActuatorCommand, ClutchMode, CommandKind, Direction, Event, EventKind, Goal, Level, Mode,
    Refusal, SensorSample, State,
};
use std::f64::consts::TAU;
use std::time::Duration;

const LOCKIN_TIME_CONSTANT_S: f64 = 0.06;
const IDENTIFY_WINDOW_S: f64 = 3.0;
const IDENTIFY_INTERVAL_S: f64 = 0.05;
/// The estimate counts as settled after staying within this for `SETTLE_S`.
const SETTLE_TOLERANCE: f64 = 0.015;
const SETTLE_S: f64 = 1.0;
/// A settled estimate that moves by more than this means the resonance moved.
const MOVED_TOLERANCE: f64 = 0.04;
const STANDSTILL_ROTOR_HZ: f64 = 0.5;
const STANDSTILL_SPEED_M_S: f64 = 0.01;
/// How long the robot keeps moving after its drive is cut at creep, at the speed it
/// had: the rotor spins down and the last impulses still roll it. Learnt at every
/// stop at a goal or a limit; this is the first guess (the simulator's robots).
const FIRST_COAST_S: f64 = 0.1;
/// Near a goal or a travel limit the drive slows to this speed (below the knee, so by
/// frequency, away from resonance): cut from full speed above resonance, the rotor
/// spins down through resonance and the robot coasts ten times further, and less
/// predictably.
const APPROACH_SPEED: f64 = 0.2;
/// The slow-down is planned for the ramp down to creep plus this, plus a margin.
const APPROACH_SETTLE_S: f64 = 0.6;
const APPROACH_MARGIN_M: f64 = 0.015;
/// Creeping slower than this (a load holds the robot back), the approach speed rises
/// by `APPROACH_RAISE_PER_S` until it moves again.
const CREEP_MIN_M_S: f64 = 0.008;
const APPROACH_RAISE_PER_S: f64 = 0.15;
/// At full speed the seeker starts once the phase is this close to its target.
const SEEK_ENGAGE_RAD: f64 = 0.1;
/// Electrical power below this is "at rest" for metres per joule: a parked robot draws
/// about 0.1 mW, a goal creeping to its end about 50 mW (so 50 mW was too high).
const MIN_POWER_W: f64 = 0.005;

/// Why the controller refused an operator's command (the ack's reason).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandRefused {
    #[error("the robot has a fault and cannot drive: {0}")]
    Fault(String),
    #[error("speed must be between 0.0 and 1.0, got {0}")]
    Speed(f64),
    #[error("direction must be forward or reverse to drive")]
    NoDirection,
    #[error(transparent)]
    Goal(#[from] goal::GoalOutOfRange),
    #[error("{0}")]
    OutsideTravelLimits(String),
}

impl CommandRefused {
    /// The code an ack carries.
    pub fn code(&self) -> Refusal {
        match self {
            CommandRefused::Fault(_) => Refusal::Fault,
            CommandRefused::OutsideTravelLimits(_) => Refusal::OutsideTravelLimits,
            CommandRefused::Speed(_) | CommandRefused::NoDirection | CommandRefused::Goal(_) => {
                Refusal::OutOfRange
            }
        }
    }
}

/// Why the motor is held stopped regardless of the operator's target.
#[derive(Debug, Clone, PartialEq)]
enum Hold {
    Failsafe(String),
    Fault(String),
}

/// Filtered measurements.
#[derive(Debug, Clone, Default)]
struct Measured {
    last_t_ns: Option<u64>,
    rotor_hz: f64,
    chassis_velocity_m_s: f64,
    odometry_m: f64,
    power_w: f64,
    /// What the motor draws from its supply: k_t·I·ω + R·I².
    electrical_power_w: f64,
    clutch: ClutchMode,
    t_ns: u64,
}

/// Tracks whether the resonance estimate is settled, and notices when it moves.
#[derive(Debug, Clone, Default)]
struct Settling {
    candidate_hz: f64,
    candidate_since_s: f64,
    reference_hz: Option<f64>,
}

/// The controller with its backend.
pub struct Controller {
    backend: Box<dyn Backend>,
    config: ControllerConfig,
    samples: Vec<SensorSample>,
    lockin: LockIn,
    identifier: Identifier,
    slip: SlipMonitor,
    /// Watches the slip monitor's buckets for a load dropped (`lighter.rs`).
    lighter: lighter::LighterLoad,
    load_lightened: bool,
    measured: Measured,
    resonance: Option<Resonance>,
    settling: Settling,
    next_identify_s: f64,
    direction: Direction,
    speed: f64,
    drive_hz: f64,
    clutch_request: ClutchMode,
    guard: BackslipGuard,
    seeker: Seeker,
    learned_knee_hz: Option<f64>,
    limited: bool,
    hold: Option<Hold>,
    mode: Mode,
    now_s: f64,
    events: Vec<Event>,
    goal: Option<ActiveGoal>,
    /// Odometry at the position's zero.
    zero_m: f64,
    coast: Coast,
    /// While approaching a goal or a limit: the speed allowed.
    approach_cap: Option<f64>,
    carried: carried::CarriedWatch,
}

/// Learns how far the robot coasts once its drive is cut.
#[derive(Debug, Clone, Copy)]
struct Coast {
    seconds: f64,
    /// A stop being watched: position and speed when the drive was cut.
    watching: Option<(f64, f64)>,
}

impl Default for Coast {
    fn default() -> Self {
        Coast {
            seconds: FIRST_COAST_S,
            watching: None,
        }
    }
}

impl std::fmt::Debug for Controller {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("backend", &self.backend.kind())
            .field("mode", &self.mode)
            .field("direction", &self.direction)
            .field("speed", &self.speed)
            .field("drive_hz", &self.drive_hz)
            .finish_non_exhaustive()
    }
}

impl Controller {
    pub fn new(backend: Box<dyn Backend>, config: ControllerConfig) -> Self {
        Controller {
            backend,
            lockin: LockIn::new(LOCKIN_TIME_CONSTANT_S),
            identifier: Identifier::new(
                config.unbalance_kg_m,
                config.oscillating_mass_kg,
                IDENTIFY_WINDOW_S,
            ),
            slip: SlipMonitor::new(config.idler_noise_m_s),
            lighter: lighter::LighterLoad::default(),
            load_lightened: false,
            config,
            samples: Vec::with_capacity(64),
            measured: Measured::default(),
            resonance: None,
            settling: Settling::default(),
            next_identify_s: 0.0,
            direction: Direction::None,
            speed: 0.0,
            drive_hz: 0.0,
            clutch_request: ClutchMode::Forward,
            guard: BackslipGuard::default(),
            seeker: Seeker::default(),
            learned_knee_hz: None,
            limited: false,
            hold: None,
            mode: Mode::Idle,
            now_s: 0.0,
            events: Vec::new(),
            goal: None,
            zero_m: 0.0,
            coast: Coast::default(),
            approach_cap: None,
            carried: carried::CarriedWatch::default(),
        }
    }

    /// Where the robot is along its track: odometry since the zero.
    pub fn position_m(&self) -> f64 {
        self.measured.odometry_m - self.zero_m
    }

    /// Puts up (or takes down) the fence along the track, in position terms.
    pub fn set_travel_limits(&mut self, limits: Option<TravelLimits>) {
        self.config.travel_limits = limits;
    }

    /// The settings the controller runs by.
    pub fn config(&self) -> &ControllerConfig {
        &self.config
    }

    /// Which backend the controller drives.
    pub fn backend_kind(&self) -> proto::BackendKind {
        self.backend.kind()
    }

    /// The goal being driven to, if any.
    pub fn goal(&self) -> Option<ActiveGoal> {
        self.goal
    }

    /// How long the robot coasts after a stop, as learnt so far.
    pub fn coast_s(&self) -> f64 {
        self.coast.seconds
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The rotor set-point being commanded.
    pub fn drive_hz(&self) -> f64 {
        self.drive_hz
    }

    pub fn resonance(&self) -> Option<Resonance> {
        self.resonance
    }

    pub fn backslip_ratio(&self) -> f64 {
        self.slip.ratio()
    }

    pub fn backend_health(&self) -> crate::backend::Health {
        self.backend.health()
    }

    /// Takes an operator's command, or says why not.
    pub fn command(&mut self, kind: &CommandKind) -> Result<(), CommandRefused> {
        match *kind {
            CommandKind::Stop => {
                self.halt();
                Ok(())
            }
            CommandKind::ZeroPosition => {
                self.zero_m = self.measured.odometry_m;
                Ok(())
            }
            CommandKind::Drive { direction, speed } => self.start_drive(direction, speed, None),
            CommandKind::DriveUntil {
                direction,
                speed,
                until,
            } => self.start_drive(direction, speed, Some(until)),
        }
    }

    fn start_drive(
        &mut self,
        direction: Direction,
        speed: f64,
        until: Option<Goal>,
    ) -> Result<(), CommandRefused> {
        if !(speed.is_finite() && (0.0..=1.0).contains(&speed)) {
            return Err(CommandRefused::Speed(speed));
        }
        // Speed 0 is how clients stop (a zero Twist, a released key): a stop, taken in
        // any mode, whatever its direction or goal.
        if speed == 0.0 {
            self.halt();
            return Ok(());
        }
        if let Some(Hold::Fault(reason)) = &self.hold {
            return Err(CommandRefused::Fault(reason.clone()));
        }
        if direction == Direction::None {
            return Err(CommandRefused::NoDirection);
        }
        if let Some(goal) = until {
            goal::check(goal)?;
        }
        if let Some(fence) = self.config.travel_limits {
            let distance = match until {
                Some(Goal::DistanceM(d)) => Some(d),
                _ => None,
            };
            if let Some(why) = fence.refusal(self.position_m(), goal::sign_of(direction), distance)
            {
                return Err(CommandRefused::OutsideTravelLimits(why));
            }
        }
        self.speed = speed;
        self.direction = direction;
        // A new drive replaces any goal; a plain drive has none.
        self.goal = until.map(|g| ActiveGoal::new(g, self.position_m(), self.now_s, direction));
        Ok(())
    }

    /// Stops the drive and forgets its goal.
    fn halt(&mut self) {
        self.seeker.disengage();
        self.speed = 0.0;
        self.direction = Direction::None;
        self.goal = None;
        self.approach_cap = None;
    }

    /// Stops at a goal or a limit, watching the coast to learn from it.
    fn halt_at_mark(&mut self) {
        if self.measured.chassis_velocity_m_s.abs() > 0.001 {
            self.coast.watching = Some((self.position_m(), self.measured.chassis_velocity_m_s));
        }
        self.halt();
    }

    /// Metres to the nearest place ahead where the robot must stop by itself.
    fn room_ahead_m(&self) -> Option<f64> {
        let position = self.position_m();
        let goal = self.goal.and_then(|g| g.room_m(position));
        let fence = self
            .config
            .travel_limits
            .map(|f| f.room_m(position, goal::sign_of(self.direction)));
        match (goal, fence) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The speed allowed near a goal or a limit: creep, from far enough out that the
    /// drive has ramped down by the time it gets there; raised while a load stalls it.
    fn approach(&mut self, dt: f64) -> Option<f64> {
        let Some(room) = self.room_ahead_m() else {
            self.approach_cap = None;
            return None;
        };
        let c = &self.config;
        let creep_hz =
            c.min_drive_hz + APPROACH_SPEED / c.knee_speed * (self.knee_hz() - c.min_drive_hz);
        let ramp_down_s = (self.drive_hz - creep_hz).max(0.0) / c.ramp_hz_per_s;
        let v = self.measured.chassis_velocity_m_s.abs();
        let needed = v * (ramp_down_s + APPROACH_SETTLE_S) + APPROACH_MARGIN_M;
        if room > needed && self.approach_cap.is_none() {
            return None;
        }
        let cap = self.approach_cap.get_or_insert(APPROACH_SPEED);
        if v < CREEP_MIN_M_S && self.drive_hz <= creep_hz + 0.5 {
            *cap = (*cap + APPROACH_RAISE_PER_S * dt).min(1.0);
        }
        Some(*cap)
    }

    /// Stops the motor until `clear_failsafe` (the commanding station went silent).
    pub fn enter_failsafe(&mut self, reason: impl Into<String>) {
        if self.hold.is_none() {
            let reason = reason.into();
            self.push_event(EventKind::Failsafe, Level::Error, reason.clone());
            self.hold = Some(Hold::Failsafe(reason));
            // A goal never resumes after a failsafe: it is forgotten with the drive.
            self.halt();
        }
    }

    pub fn clear_failsafe(&mut self) {
        if matches!(self.hold, Some(Hold::Failsafe(_))) {
            self.hold = None;
        }
    }

    /// Events since the last call, oldest first.
    pub fn drain_events(&mut self) -> Vec<Event> {
        std::mem::take(&mut self.events)
    }

    /// One control period: read the samples up to `now`, update, command the backend.
    pub fn tick(&mut self, now: Duration) {
        let dt = (now.as_secs_f64() - self.now_s).max(0.0);
        self.now_s = now.as_secs_f64();
        let mut samples = std::mem::take(&mut self.samples);
        samples.clear();
        let read = self
            .backend
            .read(now, &mut samples)
            .map_err(|e| e.to_string());
        // A reading that cannot be true is a backend fault: nothing of it may reach the
        // filters, or one NaN would poison them for good.
        let read = read.and_then(|()| match samples.iter().find_map(|s| s.check().err()) {
            Some(bad) => Err(format!("the backend sent an {bad}")),
            None => Ok(()),
        });
        match read {
            Ok(()) => {
                if matches!(self.hold, Some(Hold::Fault(_))) && self.backend.health().connected {
                    // Back, but stopped: the operator decides when to drive again, and
                    // the estimates start afresh from the backend's new readings.
                    self.hold = None;
                    self.forget_measurements();
                    self.push_event(
                        EventKind::BackendRestored,
                        Level::Info,
                        "backend healthy again: stopped until the next command".into(),
                    );
                }
                for sample in &samples {
                    self.absorb(sample);
                }
                self.identify();
            }
            Err(reason) => self.fault(reason),
        }
        self.samples = samples;
        self.enforce_goal_and_limits();
        self.watch_carried();
        self.learn_coast();
        self.steer(dt);
        let command = ActuatorCommand {
            rotor_speed_hz: self.drive_hz as f32,
            clutch: self.clutch_request,
        };
        if let Err(e) = self.backend.apply(&command) {
            self.fault(e.to_string());
            self.drive_hz = 0.0;
        }
    }

    fn fault(&mut self, reason: String) {
        if !matches!(&self.hold, Some(Hold::Fault(r)) if *r == reason) {
            self.push_event(EventKind::Fault, Level::Error, reason.clone());
        }
        self.hold = Some(Hold::Fault(reason));
        self.halt();
    }

    /// Everything learnt from the backend's readings, except where the robot is: after a
    /// fault nothing measured before it can be trusted to continue smoothly.
    fn forget_measurements(&mut self) {
        self.measured = Measured {
            odometry_m: self.measured.odometry_m,
            clutch: self.measured.clutch,
            ..Measured::default()
        };
        self.lockin.reset();
        self.identifier.clear();
        self.slip.reset();
        self.lighter.reset();
        self.resonance = None;
        self.settling = Settling::default();
        self.learned_knee_hz = None;
        self.guard = BackslipGuard::default();
        self.seeker = Seeker::default();
        self.drive_hz = 0.0;
    }

    fn absorb(&mut self, s: &SensorSample) {
        let dt = match self.measured.last_t_ns.replace(s.t_ns) {
            Some(last) => s.t_ns.saturating_sub(last) as f64 * 1e-9,
            None => 0.0,
        };
        let m = &mut self.measured;
        m.t_ns = s.t_ns;
        m.clutch = s.clutch;
        let ema = |value: &mut f64, sample: f64, tau: f64| {
            *value += (dt / tau).min(1.0) * (sample - *value)
        };
        ema(&mut m.rotor_hz, f64::from(s.rotor_speed_hz), 0.02);
        ema(
            &mut m.chassis_velocity_m_s,
            f64::from(s.idler_velocity_m_s),
            0.25,
        );
        let power = self.config.torque_constant_nm_a
            * f64::from(s.motor_current_a)
            * f64::from(s.rotor_speed_hz)
            * TAU;
        ema(&mut m.power_w, power, 0.1);
        let current = f64::from(s.motor_current_a);
        let electrical = (power + self.config.winding_resistance_ohm * current * current).max(0.0);
        ema(&mut m.electrical_power_w, electrical, 0.25);
        m.odometry_m += f64::from(s.idler_velocity_m_s) * dt;
        self.seeker.sample(
            s.t_ns as f64 * 1e-9,
            f64::from(s.rotor_angle_rad),
            goal::sign_of(self.direction) * f64::from(s.idler_velocity_m_s) * dt,
            electrical,
            dt,
            self.drive_hz,
        );
        let direction = match s.clutch {
            ClutchMode::Reverse => -1.0,
            _ => 1.0,
        };
        let bucket = self.slip.update(
            f64::from(s.rotor_angle_rad),
            f64::from(s.idler_velocity_m_s),
            dt,
            direction,
        );
        if let Some(bucket) = bucket {
            let clean_below = guard::CLEAN_SHARE * self.config.backslip_limit;
            if self
                .lighter
                .observe(bucket.speed_m_s, bucket.ratio, clean_below, self.drive_hz)
            {
                self.load_lightened = true;
            }
        }
        if m.rotor_hz > 1.0 {
            self.lockin
                .update(f64::from(s.stroke_m), f64::from(s.rotor_angle_rad), dt);
        } else {
            self.lockin.reset();
        }
    }

    fn identify(&mut self) {
        if self.now_s < self.next_identify_s {
            return;
        }
        self.next_identify_s = self.now_s + IDENTIFY_INTERVAL_S;
        let amplitude = self.lockin.amplitude_m();
        if !(self.lockin.settled() && self.measured.rotor_hz > 4.0 && amplitude > 2e-5) {
            return;
        }
        self.identifier.add(
            self.now_s,
            TAU * self.measured.rotor_hz,
            amplitude,
            self.lockin.phase_lag_rad(),
        );
        let Some(estimate) = self.identifier.estimate() else {
            return;
        };
        self.resonance = Some(estimate);
        let f = estimate.natural_freq_hz;
        let s = &mut self.settling;
        if (f - s.candidate_hz).abs() > SETTLE_TOLERANCE * s.candidate_hz {
            s.candidate_hz = f;
            s.candidate_since_s = self.now_s;
        }
        match s.reference_hz {
            Some(reference) if (f - reference).abs() > MOVED_TOLERANCE * reference => {
                s.reference_hz = None;
                self.learned_knee_hz = None;
                let message = format!("resonance moved from {reference:.2} Hz towards {f:.2} Hz");
                self.push_event(EventKind::ResonanceMoved, Level::Info, message);
            }
            None if self.now_s - s.candidate_since_s >= SETTLE_S => {
                s.reference_hz = Some(s.candidate_hz);
            }
            _ => {}
        }
    }

    /// Tells, once an episode, of a robot carried on with its drive off (`carried.rs`),
    /// and of its being carried past a travel limit.
    fn watch_carried(&mut self) {
        let position = self.position_m();
        let v = self.measured.chassis_velocity_m_s;
        let idle = self.drive_hz == 0.0 && self.measured.rotor_hz.abs() < STANDSTILL_ROTOR_HZ;
        let way = if v < 0.0 { "backwards" } else { "forwards" };
        if let Some(away) = self.carried.update(self.now_s, idle, v, position) {
            let message = format!(
                "carried on {way} at {:.2} m/s with the drive off ({:.2} m in {:.1} s, speeding up or longer than a coast): a load or a slope pulls the robot the way its clutches roll freely, and nothing on board can stop it",
                away.speed_m_s.abs(),
                away.distance_m,
                away.seconds
            );
            self.push_event(EventKind::CarriedAway, Level::Error, message);
        }
        let Some(fence) = self.config.travel_limits else {
            return;
        };
        let outside = if position < fence.min_m {
            Some(("lower", fence.min_m))
        } else if position > fence.max_m {
            Some(("upper", fence.max_m))
        } else {
            None
        };
        if let Some((name, limit)) = outside.filter(|_| self.carried.first_outside()) {
            let message = format!(
                "carried {way} past the {name} travel limit ({limit} m) with the drive off, at {:.2} m/s",
                v.abs()
            );
            self.push_event(EventKind::TravelLimit, Level::Error, message);
        }
    }

    /// Stops the drive at its goal or a travel limit, before it is carried past.
    fn enforce_goal_and_limits(&mut self) {
        if self.speed == 0.0 {
            return;
        }
        let (position, v, coast) = (
            self.position_m(),
            self.measured.chassis_velocity_m_s,
            self.coast.seconds,
        );
        if let Some(goal) = self.goal {
            if goal.reached(position, self.now_s, v, coast) {
                let message = match goal.goal {
                    Goal::DistanceM(d) => format!(
                        "goal of {d} m reached: stopping at {position:.3} m (travelled {:.3} m before the coast)",
                        d - goal.remaining(position, self.now_s)
                    ),
                    Goal::DurationS(t) => format!("goal of {t} s reached: stopping"),
                };
                self.halt_at_mark();
                self.push_event(EventKind::GoalReached, Level::Info, message);
                return;
            }
        }
        if let Some(fence) = self.config.travel_limits {
            let sign = goal::sign_of(self.direction);
            if fence.must_stop(position, sign, v, coast) {
                let limit = if sign > 0.0 { fence.max_m } else { fence.min_m };
                let message =
                    format!("stopping at {position:.3} m for the travel limit at {limit} m");
                self.halt_at_mark();
                self.push_event(EventKind::TravelLimit, Level::Warning, message);
            }
        }
    }

    /// Once a watched stop comes to rest: how long, at the speed it had, the robot
    /// went on moving.
    fn learn_coast(&mut self) {
        let Some((from, speed)) = self.coast.watching else {
            return;
        };
        if self.speed > 0.0 || self.hold.is_some() {
            self.coast.watching = None;
            return;
        }
        let at_rest = self.measured.rotor_hz.abs() < STANDSTILL_ROTOR_HZ
            && self.measured.chassis_velocity_m_s.abs() < 0.002;
        if at_rest {
            self.coast.watching = None;
            let seconds = (self.position_m() - from) / speed;
            if seconds.is_finite() && (0.0..=2.0).contains(&seconds) {
                self.coast.seconds += 0.5 * (seconds - self.coast.seconds);
            }
        }
    }

    fn requested_clutch(&self) -> ClutchMode {
        match self.direction {
            Direction::Forward => ClutchMode::Forward,
            Direction::Reverse => ClutchMode::Reverse,
            Direction::None => self.clutch_request,
        }
    }

    /// The frequency loop and the mode.
    fn steer(&mut self, dt: f64) {
        self.limited = false;
        // Taken every tick: a drop seen while stopped says nothing of the next drive.
        let lightened = std::mem::take(&mut self.load_lightened);
        let mode = if let Some(hold) = &self.hold {
            self.drive_hz = 0.0;
            match hold {
                Hold::Failsafe(_) => Mode::Failsafe,
                Hold::Fault(_) => Mode::Fault,
            }
        } else if self.speed == 0.0 {
            self.drive_hz = 0.0;
            Mode::Idle
        } else if self.measured.clutch != self.requested_clutch() {
            self.switch_clutch();
            Mode::Idle
        } else {
            self.drive(dt);
            self.guard_backslip(dt, lightened);
            if self.settling.reference_hz.is_none() {
                Mode::Identifying
            } else if self.limited || self.guard_binds() {
                Mode::Limiting
            } else {
                Mode::Tracking
            }
        };
        if mode != self.mode {
            let message = format!("mode {:?} -> {:?}", self.mode, mode).to_lowercase();
            self.mode = mode;
            let level = match mode {
                Mode::Failsafe | Mode::Fault => Level::Error,
                Mode::Limiting => Level::Warning,
                _ => Level::Info,
            };
            self.push_event(EventKind::ModeChanged, level, message);
        }
    }

    /// Stop, wait for standstill, then switch the clutches; the backend engages them.
    fn switch_clutch(&mut self) {
        self.drive_hz = 0.0;
        self.seeker.disengage();
        self.lockin.reset();
        self.identifier.clear();
        self.slip.reset();
        self.lighter.reset();
        self.settling.reference_hz = None;
        self.learned_knee_hz = None;
        let at_rest = self.measured.rotor_hz.abs() < STANDSTILL_ROTOR_HZ
            && self.measured.chassis_velocity_m_s.abs() < STANDSTILL_SPEED_M_S;
        let wanted = self.requested_clutch();
        if at_rest && self.clutch_request != wanted {
            self.clutch_request = wanted;
            let message = format!("clutches switched to {wanted:?}").to_lowercase();
            self.push_event(EventKind::ClutchSwitched, Level::Info, message);
        }
    }

    fn drive(&mut self, dt: f64) {
        let c = self.config.clone();
        let ramp = c.ramp_hz_per_s * dt;
        if self.drive_hz < c.min_drive_hz {
            self.drive_hz = c.min_drive_hz;
        }
        let mut scaled = self.speed;
        if let Some(cap) = self.approach(dt) {
            scaled = scaled.min(cap);
        }
        let settled = self.lockin.settled();
        let phase = self.lockin.phase_lag_rad();
        let mut step = if scaled >= c.knee_speed {
            if settled {
                let share = (scaled - c.knee_speed) / (1.0 - c.knee_speed);
                let mut target =
                    c.knee_phase_rad + share * (c.full_speed_phase_rad - c.knee_phase_rad);
                let slope = self.phase_slope_rad_per_hz();
                self.learn_knee(phase, slope);
                if scaled >= 1.0 {
                    // Full speed: as fast as the ground allows, found by trying.
                    if (target - phase).abs() < SEEK_ENGAGE_RAD {
                        self.seeker.engage(self.now_s);
                    }
                    self.seeker.take_step(slope);
                    target += self.seeker.offset_rad();
                } else {
                    self.seeker.disengage();
                }
                (c.phase_gain_per_s * (target - phase) / slope * dt).clamp(-ramp, ramp)
            } else {
                // No phase yet: spin up.
                ramp
            }
        } else {
            let target_hz =
                c.min_drive_hz + scaled / c.knee_speed * (self.knee_hz() - c.min_drive_hz);
            (target_hz - self.drive_hz).clamp(-ramp, ramp)
        };
        // The seeker's steps go straight into the drive, as fast as it ramps: the phase
        // loop alone would take a second to get there.
        step = self.seeker.feed_forward(step, ramp);
        if step > 0.0 {
            // The motor cannot follow (Sommerfeld) or runs at its power limit: hold.
            let lagging = self.drive_hz > self.measured.rotor_hz + 1.0;
            let at_power = self.measured.power_w > 0.95 * c.max_power_w;
            if lagging || at_power {
                step = 0.0;
                self.limited = true;
            }
        }
        let mut next = self.drive_hz + step;
        if next > c.max_speed_hz {
            self.limited = true;
        }
        if let Some(ceiling) = self.guard.ceiling_hz() {
            // Down to the ground's ceiling at once if need be: it is slipping there.
            next = next.min(ceiling.max(self.drive_hz - 4.0 * ramp));
        }
        self.drive_hz = next.clamp(c.min_drive_hz, c.max_speed_hz);
        if self.limited || self.guard_binds() {
            // Not the seeker's doing: what it measures now says nothing of its last step.
            self.seeker.disturbed(self.now_s);
        }
    }

    /// Whether the back-slip guard holds the drive below where it would go.
    fn guard_binds(&self) -> bool {
        self.guard
            .ceiling_hz()
            .is_some_and(|c| self.drive_hz >= c - 0.05)
    }

    /// Where the stroke lags by `knee_phase_rad`: learned while tracking near it,
    /// otherwise predicted from the identified resonance.
    fn knee_hz(&self) -> f64 {
        let c = &self.config;
        let predicted = self.resonance.map(|r| {
            r.natural_freq_hz
                * robot_model::closed_form::freq_ratio_for_phase(
                    r.damping_ratio.clamp(0.03, 0.5),
                    c.knee_phase_rad,
                )
        });
        self.learned_knee_hz
            .or(predicted)
            .unwrap_or(c.default_knee_hz)
            .clamp(c.min_drive_hz + 1.0, c.max_speed_hz)
    }

    fn learn_knee(&mut self, phase: f64, slope: f64) {
        let c = &self.config;
        if (phase - c.knee_phase_rad).abs() < 0.1 {
            let estimate = self.measured.rotor_hz + (c.knee_phase_rad - phase) / slope;
            let knee = self.learned_knee_hz.get_or_insert(estimate);
            *knee += 0.05 * (estimate - *knee);
        }
    }

    /// dψ/df at the current drive frequency from the identified resonance (SDOF form).
    fn phase_slope_rad_per_hz(&self) -> f64 {
        let (fn_hz, zeta) = self
            .resonance
            .map(|r| (r.natural_freq_hz, r.damping_ratio.clamp(0.03, 0.5)))
            .unwrap_or((15.0, 0.1));
        let r = self.drive_hz / fn_hz;
        let slope_r =
            2.0 * zeta * (1.0 + r * r) / ((1.0 - r * r).powi(2) + (2.0 * zeta * r).powi(2));
        (slope_r / fn_hz).clamp(0.03, 1.5)
    }

    /// The back-slip guard (see `guard.rs`): slip sets in sharply above some drive
    /// frequency and the slip window lags, so the guard keeps a ceiling just under where
    /// the ground gave way and probes above it, and lifts it when the load got lighter
    /// (`lighter.rs`).
    fn guard_backslip(&mut self, dt: f64, load_lightened: bool) {
        if load_lightened && self.guard.lift() {
            // The slip the window still holds was the heavier load's.
            self.slip.reset();
        }
        let step = self.guard.step(
            self.slip.ratio(),
            self.slip.recent_ratio(),
            self.config.backslip_limit,
            self.drive_hz,
            (self.config.min_drive_hz, self.config.max_speed_hz),
            dt,
        );
        if let GuardStep::Slipped { ratio } = step {
            let message = format!(
                "back-slip {:.1} % of distance rolled: backing off",
                100.0 * ratio
            );
            self.push_event(EventKind::BackSlip, Level::Warning, message);
            self.seeker.disturbed(self.now_s);
        }
    }

    fn push_event(&mut self, kind: EventKind, level: Level, message: String) {
        self.events.push(Event {
            t_ns: (self.now_s * 1e9) as u64,
            kind,
            level,
            mode: self.mode,
            message,
        });
    }

    /// The state as published; `seq` is the publisher's counter.
    pub fn state(&self, seq: u64) -> State {
        let omega = TAU * self.measured.rotor_hz;
        let amplitude = if self.lockin.settled() {
            self.lockin.amplitude_m()
        } else {
            0.0
        };
        let c = &self.config;
        let health = self.backend.health();
        State {
            t_ns: (self.now_s * 1e9) as u64,
            seq,
            mode: self.mode,
            direction: self.direction,
            speed_setpoint: self.speed,
            drive_freq_hz: self.drive_hz,
            natural_freq_hz: self.resonance.map_or(0.0, |r| r.natural_freq_hz),
            damping_ratio: self.resonance.map_or(0.0, |r| r.damping_ratio),
            phase_lag_rad: if self.lockin.settled() {
                self.lockin.phase_lag_rad()
            } else {
                0.0
            },
            stroke_amplitude_m: amplitude,
            transmitted_force_n: amplitude
                * c.spring_stiffness_n_m.hypot(c.spring_damping_n_s_m * omega),
            chassis_velocity_m_s: self.measured.chassis_velocity_m_s,
            odometry_m: self.measured.odometry_m,
            backslip_ratio: self.slip.ratio(),
            backend: self.backend.kind(),
            link_frames: health.frames_received,
            link_crc_errors: health.crc_errors,
            link_resyncs: health.resyncs,
            electrical_power_w: self.measured.electrical_power_w,
            metres_per_joule: if self.measured.electrical_power_w > MIN_POWER_W {
                self.measured.chassis_velocity_m_s.abs() / self.measured.electrical_power_w
            } else {
                0.0
            },
            goal: self.goal.map(|g| g.goal),
            goal_remaining: self
                .goal
                .map_or(0.0, |g| g.remaining(self.position_m(), self.now_s).max(0.0)),
            position_m: self.position_m(),
        }
    }
}
