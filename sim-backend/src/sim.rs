//! The simulator's step API: actuator commands in, sensor samples out. Plain synchronous
//! code; time only moves when the caller says so, so runs are reproducible.

use crate::model::{ContactMode, Derived, Load, Model, ModelInputs, MotorKind, State, Trig};
use crate::sensors::NoiseSource;
use proto::{ActuatorCommand, ClutchMode, SensorSample};
use robot_model::params::{
    non_negative, positive, MotorParams, ParamError, RobotParams, SurfaceParams,
};
use robot_model::surface;
use robot_model::SensorConfig;
use std::f64::consts::TAU;

/// The default integration step: 1 ms, at least 50 steps per cycle up to the motor's
/// 20 Hz. Accurate to better than 0.1 % on mean speed (see the step-halving test).
pub const DEFAULT_MAX_STEP_S: f64 = 1e-3;

/// The shortest integration step taken: 1 µs, a thousandth of the default. Smaller
/// ones add nothing the step-halving test can see and make a second of simulated time
/// hours of computing (1e-12 s: 10^12 steps).
pub const MIN_MAX_STEP_S: f64 = 1e-6;

/// Everything a simulation is built from.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub robot: RobotParams,
    pub motor: MotorParams,
    pub surface: SurfaceParams,
    pub motor_kind: MotorKind,
    pub load: Load,
    /// Ground inclination, positive uphill in the forward direction.
    pub slope_rad: f64,
    /// Clamp the chassis to the ground (the paper's held-chassis analysis, eqs. 1-8).
    pub hold_chassis: bool,
    /// Longest integration step; every `advance` is cut into equal steps no longer.
    pub max_step_s: f64,
    pub sensors: SensorConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            robot: RobotParams::default(),
            motor: MotorParams::default(),
            surface: surface::PV,
            motor_kind: MotorKind::Dc,
            load: Load::None,
            slope_rad: 0.0,
            hold_chassis: false,
            max_step_s: DEFAULT_MAX_STEP_S,
            sensors: SensorConfig::default(),
        }
    }
}

impl SimConfig {
    pub fn validate(&self) -> Result<(), ParamError> {
        self.robot.validate()?;
        self.motor.validate()?;
        self.surface.validate()?;
        if self.max_step_s.is_nan() || self.max_step_s < MIN_MAX_STEP_S {
            return Err(ParamError::Inconsistent(format!(
                "--max-step-s must be at least {MIN_MAX_STEP_S:e} s, got {:?} (the integration step)",
                self.max_step_s
            )));
        }
        if !(self.slope_rad.is_finite() && self.slope_rad.abs() < std::f64::consts::FRAC_PI_2) {
            return Err(ParamError::Inconsistent(format!(
                "slope {} rad is not an incline a robot can stand on",
                self.slope_rad
            )));
        }
        if let Load::Dynamometer {
            stiffness_n_m,
            damping_n_s_m,
            ..
        } = self.load
        {
            positive("dynamometer stiffness_n_m", stiffness_n_m)?;
            non_negative("dynamometer damping_n_s_m", damping_n_s_m)?;
        }
        self.check_step_resolves_the_fastest_motion()
    }

    /// RK4 stays stable while a step times the fastest rate of the model is under 2.8;
    /// past it every figure turns to NaN. So the step must resolve the springs' ringing
    /// and damping (on the chassis alone, the lightest body they move: its wheels may
    /// slide), a dynamometer's, and for the DC motor its torque lag and speed loop, with
    /// a margin (2.0).
    fn check_step_resolves_the_fastest_motion(&self) -> Result<(), ParamError> {
        const MAX_RATE_TIMES_STEP: f64 = 2.0;
        let r = &self.robot;
        let inverse_mass = if self.hold_chassis {
            1.0 / r.oscillating_mass_kg
        } else {
            1.0 / r.oscillating_mass_kg + 1.0 / r.chassis_mass_kg
        };
        let damping =
            2.0 * r.damping_ratio * (r.spring_stiffness_n_m * r.oscillating_mass_kg).sqrt();
        // (rate in 1/s, what moves at it); named only if the step cannot follow it.
        let springs = [
            (
                (r.spring_stiffness_n_m * inverse_mass).sqrt(),
                "the springs' ringing",
            ),
            (damping * inverse_mass, "the springs' damping"),
        ];
        let dynamometer = match self.load {
            Load::Dynamometer {
                stiffness_n_m,
                damping_n_s_m,
                ..
            } => [
                (
                    (stiffness_n_m / r.chassis_mass_kg).sqrt(),
                    "the dynamometer's spring",
                ),
                (
                    damping_n_s_m / r.chassis_mass_kg,
                    "the dynamometer's damping",
                ),
            ],
            _ => [(0.0, ""); 2],
        };
        let motor = if self.motor_kind == MotorKind::Dc {
            let m = &self.motor;
            let inertia = m.rotor_inertia_kg_m2 + r.eccentric_mass_kg * r.eccentricity_m.powi(2);
            [
                (1.0 / m.time_constant_s, "the motor's torque lag"),
                (m.speed_gain_nm_s_rad / inertia, "the motor's speed loop"),
            ]
        } else {
            [(0.0, ""); 2]
        };
        let (rate, what) =
            springs
                .into_iter()
                .chain(dynamometer)
                .chain(motor)
                .fold(
                    (0.0, ""),
                    |fastest, next| {
                        if next.0 > fastest.0 {
                            next
                        } else {
                            fastest
                        }
                    },
                );
        if rate * self.max_step_s > MAX_RATE_TIMES_STEP {
            return Err(ParamError::Inconsistent(format!(
                "an integration step of {:?} s cannot follow these parameters ({what}, \
                 {rate:.0}/s): it must be at most {:.2e} s (--max-step-s), or the values \
                 are far from a real robot's",
                self.max_step_s,
                MAX_RATE_TIMES_STEP / rate
            )));
        }
        Ok(())
    }
}

/// What became of a clutch request.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClutchRequest {
    /// Engaged now.
    Applied,
    /// The chassis moves: the clutch engages at the next standstill.
    Deferred,
}

/// A simulated robot.
#[derive(Debug, Clone)]
pub struct Simulator {
    config: SimConfig,
    model: Model,
    state: State,
    mode: ContactMode,
    clutch: ClutchMode,
    pending_clutch: Option<ClutchMode>,
    /// Rotor speed set-point after the motor's limits, rad/s.
    setpoint: f64,
    time_s: f64,
    noise: NoiseSource,
    contact_events: u64,
    /// sin/cos of θ as the last sample computed them, with θ's bits: the next `advance`
    /// starts from the same θ, and the libm call is a fifth of a sample's.
    sampled_trig: Option<(u64, Trig)>,
}

impl Simulator {
    /// A robot at rest, rotor stopped, forward clutch.
    pub fn new(config: SimConfig) -> Result<Self, ParamError> {
        config.validate()?;
        let clutch = ClutchMode::Forward;
        let model = build_model(&config, clutch);
        let state = State::default();
        Ok(Simulator {
            mode: model.initial_mode(&state),
            noise: NoiseSource::new(config.sensors.seed),
            config,
            model,
            state,
            clutch,
            pending_clutch: None,
            setpoint: 0.0,
            time_s: 0.0,
            contact_events: 0,
            sampled_trig: None,
        })
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The true continuous state.
    pub fn state(&self) -> &State {
        &self.state
    }

    pub fn mode(&self) -> ContactMode {
        self.mode
    }

    pub fn clutch(&self) -> ClutchMode {
        self.clutch
    }

    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Contact switches so far (roll ↔ stick ↔ slide).
    pub fn contact_events(&self) -> u64 {
        self.contact_events
    }

    /// Rotor speed set-point in effect (after the motor's limits), Hz.
    pub fn rotor_setpoint_hz(&self) -> f64 {
        self.setpoint / TAU
    }

    /// Transmitted force, ground demand and accelerations at the current instant.
    pub fn derived(&self) -> Derived {
        self.model.derived(&self.state, self.mode, self.setpoint)
    }

    /// sin/cos of θ now: the last sample's if θ has not moved since, bit for bit (the
    /// same function of the same bits), else from libm.
    fn trig_of_theta(&self) -> Trig {
        match self.sampled_trig {
            Some((bits, trig)) if bits == self.state.theta.to_bits() => trig,
            _ => Trig::of(self.state.theta),
        }
    }

    /// Replaces the continuous state (initial conditions for tests and analyses).
    pub fn set_state(&mut self, state: State) {
        self.state = state;
        self.mode = self.model.initial_mode(&state);
    }

    /// Sets the rotor speed set-point. The ideal drive jumps to it; the DC motor's speed
    /// controller chases it within its limits.
    pub fn set_rotor_speed_hz(&mut self, speed_hz: f64) {
        let requested = if speed_hz.is_finite() {
            speed_hz * TAU
        } else {
            0.0
        };
        self.setpoint = self.model.clamp_setpoint(requested);
        if self.model.is_ideal_drive() {
            self.state.omega = self.setpoint;
        }
    }

    /// Selects the clutches. Switching under load would lock rolling wheels, so a switch
    /// requested while the chassis moves waits for the next standstill.
    pub fn request_clutch(&mut self, clutch: ClutchMode) -> ClutchRequest {
        if clutch == self.clutch {
            self.pending_clutch = None;
            return ClutchRequest::Applied;
        }
        self.pending_clutch = Some(clutch);
        if self.try_engage_pending_clutch() {
            ClutchRequest::Applied
        } else {
            ClutchRequest::Deferred
        }
    }

    /// The clutch waiting for a standstill, if any.
    pub fn pending_clutch(&self) -> Option<ClutchMode> {
        self.pending_clutch
    }

    fn try_engage_pending_clutch(&mut self) -> bool {
        match self.pending_clutch {
            Some(next) if self.mode == ContactMode::Stuck => {
                self.clutch = next;
                self.pending_clutch = None;
                self.rebuild_model();
                true
            }
            _ => false,
        }
    }

    /// Applies an actuator command (speed set-point and clutch request).
    pub fn apply(&mut self, command: &ActuatorCommand) {
        self.set_rotor_speed_hz(f64::from(command.rotor_speed_hz));
        self.request_clutch(command.clutch);
    }

    /// Advances simulated time by `dt_s` seconds in equal steps of at most `max_step_s`.
    pub fn advance(&mut self, dt_s: f64) {
        if !(dt_s > 0.0 && dt_s.is_finite()) {
            return;
        }
        let steps = (dt_s / self.config.max_step_s).ceil().max(1.0);
        let h = dt_s / steps;
        let steps = steps as usize;
        if self.pending_clutch.is_some() {
            // Step by step, so that the clutch engages at the first standstill.
            for _ in 0..steps {
                self.contact_events +=
                    self.model
                        .advance(&mut self.state, &mut self.mode, self.setpoint, h, 1)
                        as u64;
                self.try_engage_pending_clutch();
            }
        } else {
            let trig = self.trig_of_theta();
            self.contact_events += self.model.advance_from(
                &mut self.state,
                trig,
                &mut self.mode,
                self.setpoint,
                h,
                steps,
            ) as u64;
        }
        self.state.theta = self.state.theta.rem_euclid(TAU);
        self.time_s += dt_s;
    }

    /// One control period: apply `command`, advance `dt_s`, read the sensors.
    pub fn step(&mut self, command: &ActuatorCommand, dt_s: f64) -> SensorSample {
        self.apply(command);
        self.advance(dt_s);
        self.sample()
    }

    /// Reads every sensor now (noise drawn from the seeded source).
    pub fn sample(&mut self) -> SensorSample {
        let c = self.config.sensors;
        let trig = self.trig_of_theta();
        self.sampled_trig = Some((self.state.theta.to_bits(), trig));
        let derived = self
            .model
            .derived_with(&self.state, trig, self.mode, self.setpoint);
        let y = self.state;
        let n = &mut self.noise;
        let angle = n
            .measure(
                y.theta,
                c.rotor_angle_noise_rad,
                c.rotor_angle_resolution_rad,
            )
            .rem_euclid(TAU);
        SensorSample {
            t_ns: (self.time_s * 1e9).round() as u64,
            rotor_angle_rad: angle as f32,
            rotor_speed_hz: n.measure(y.omega / TAU, c.rotor_speed_noise_hz, 0.0) as f32,
            stroke_m: n.measure(y.xr, c.stroke_noise_m, c.stroke_resolution_m) as f32,
            chassis_accel_m_s2: n.measure(
                derived.chassis_accel_m_s2,
                c.chassis_accel_noise_m_s2,
                c.chassis_accel_resolution_m_s2,
            ) as f32,
            wheel_encoder_count: (y.wheel_travel * c.wheel_encoder_counts_per_m).floor() as i32,
            idler_velocity_m_s: n.measure(y.v, c.idler_velocity_noise_m_s, 0.0) as f32,
            motor_current_a: n.measure(
                derived.motor_torque_nm / self.config.motor.torque_constant_nm_a,
                c.motor_current_noise_a,
                c.motor_current_resolution_a,
            ) as f32,
            clutch: self.clutch,
        }
    }

    /// Changes the ground (e.g. driving from PV tiles onto tarmac).
    pub fn set_surface(&mut self, surface: SurfaceParams) -> Result<(), ParamError> {
        surface.validate()?;
        self.config.surface = surface;
        self.rebuild_model();
        Ok(())
    }

    /// Changes the mechanism (e.g. a payload added to the inner frame).
    pub fn set_robot(&mut self, robot: RobotParams) -> Result<(), ParamError> {
        robot.validate()?;
        self.config.robot = robot;
        self.rebuild_model();
        Ok(())
    }

    pub fn set_load(&mut self, load: Load) -> Result<(), ParamError> {
        let mut config = self.config.clone();
        config.load = load;
        config.validate()?;
        self.config = config;
        self.rebuild_model();
        Ok(())
    }

    pub fn set_hold_chassis(&mut self, hold: bool) {
        self.config.hold_chassis = hold;
        if hold {
            self.state.v = 0.0;
        }
        self.rebuild_model();
    }

    fn rebuild_model(&mut self) {
        self.model = build_model(&self.config, self.clutch);
        self.setpoint = self.model.clamp_setpoint(self.setpoint);
        if !self.model.allows(self.mode) {
            self.mode = self.model.initial_mode(&self.state);
        }
    }
}

fn build_model(config: &SimConfig, clutch: ClutchMode) -> Model {
    Model::new(ModelInputs {
        robot: &config.robot,
        motor: &config.motor,
        surface: &config.surface,
        motor_kind: config.motor_kind,
        clutch,
        load: config.load,
        slope_rad: config.slope_rad,
        hold_chassis: config.hold_chassis,
    })
}
