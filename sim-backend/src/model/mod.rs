//! The equations of motion and their integration with exactly located contact switches.
//!
//! Inner frame (absolute acceleration a_f = ẍ + ẍ_r):
//!   M·a_f = m·e·(ω²·sin θ − ω̇·cos θ) − k·x_r − c·ẋ_r − M·g·sin α
//! Rotor (Lagrange; J includes m·e²):
//!   J·ω̇ = τ − b·ω − m·e·a_f·cos θ
//! Chassis, with F = k·x_r + c·ẋ_r + load − M_c·g·sin α the force the ground must answer:
//!   stuck: ẍ = 0 while −limit_back ≤ F ≤ limit_fwd
//!   rolling: (M_c + J_w)·ẍ = F ∓ μr·N;  skidding: M_c·ẍ = F ∓ μk·N
//! The chassis equation does not involve ẍ_r or ω̇, so each mode only changes ẍ.

mod contact;
mod load;
mod motor;
mod state;

#[cfg(test)]
mod rest_tests;

pub(crate) use contact::ContactLimits;
pub use contact::ContactMode;
pub use load::Load;
pub(crate) use motor::DcDrive;
pub use motor::MotorKind;
pub use state::State;

use proto::ClutchMode;
use robot_model::params::{MotorParams, RobotParams, SurfaceParams, GRAVITY_M_S2};

/// Contact switches handled within one integration step before the rest of the step is
/// taken without looking (only reached by chattering at a friction limit).
const MAX_EVENTS_PER_STEP: usize = 16;
/// Event times are located to this many seconds.
const EVENT_TIME_TOLERANCE_S: f64 = 1e-9;

/// Everything the equations of motion need, precomputed from the parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Model {
    unbalance: f64,
    frame_mass: f64,
    inv_chassis_mass: f64,
    inv_rolling_mass: f64,
    inv_frame_mass: f64,
    stiffness: f64,
    damping: f64,
    frame_gravity: f64,
    chassis_gravity: f64,
    rolling_resistance: f64,
    kinetic_friction: f64,
    limits: ContactLimits,
    /// The load as `offset − stiffness·x − damping·v` (every `Load` is linear).
    load_offset: f64,
    load_stiffness: f64,
    load_damping: f64,
    drive: Drive,
    hold_chassis: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Drive {
    Ideal,
    Dc(DcDrive),
}

/// The chassis equation in one contact mode.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ChassisLaw {
    /// Ground friction opposing the motion (signed), N.
    friction: f64,
    /// 1 / moving mass; 0 while stuck.
    inv_mass: f64,
}

/// sin θ and cos θ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Trig {
    sin: f64,
    cos: f64,
}

impl Trig {
    #[inline(always)]
    pub(crate) fn of(theta: f64) -> Trig {
        let (sin, cos) = theta.sin_cos();
        Trig { sin, cos }
    }

    /// sin and cos of θ + δ by the addition theorem, with sin δ and cos δ from their
    /// Taylor series (error below 1e-13 for |δ| ≤ 0.25 rad, i.e. 40 Hz at a 1 ms step).
    #[inline(always)]
    fn advanced(self, delta: f64) -> Trig {
        if delta.abs() > 0.25 {
            return Trig::of(delta).rotate(self);
        }
        // Horner form with constant reciprocals: divisions would dominate the step.
        let d2 = delta * delta;
        let sin_d = delta
            * (1.0
                - d2 * (1.0 / 6.0)
                    * (1.0
                        - d2 * (1.0 / 20.0)
                            * (1.0 - d2 * (1.0 / 42.0) * (1.0 - d2 * (1.0 / 72.0)))));
        let cos_d = 1.0
            - d2 * 0.5
                * (1.0
                    - d2 * (1.0 / 12.0)
                        * (1.0
                            - d2 * (1.0 / 30.0)
                                * (1.0 - d2 * (1.0 / 56.0) * (1.0 - d2 * (1.0 / 90.0)))));
        Trig {
            sin: sin_d,
            cos: cos_d,
        }
        .rotate(self)
    }

    /// The angle sum: self is δ, `base` is θ.
    #[inline(always)]
    fn rotate(self, base: Trig) -> Trig {
        Trig {
            sin: base.sin * self.cos + base.cos * self.sin,
            cos: base.cos * self.cos - base.sin * self.sin,
        }
    }
}

/// Quantities derived from a state that the sensors and analyses report.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Derived {
    /// k·x_r + c·ẋ_r: pushed from the inner frame into the chassis.
    pub transmitted_force_n: f64,
    /// The net force the ground has to answer (transmitted + load + slope).
    pub ground_demand_n: f64,
    pub chassis_accel_m_s2: f64,
    /// Torque on the rotor shaft from the motor (for the ideal drive: what it would take).
    pub motor_torque_nm: f64,
}

/// The environment a model is built for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct ModelInputs<'a> {
    pub robot: &'a RobotParams,
    pub motor: &'a MotorParams,
    pub surface: &'a SurfaceParams,
    pub motor_kind: MotorKind,
    pub clutch: ClutchMode,
    pub load: Load,
    pub slope_rad: f64,
    pub hold_chassis: bool,
}

impl Model {
    pub fn new(inputs: ModelInputs<'_>) -> Self {
        let r = inputs.robot;
        let normal = r.total_mass_kg() * GRAVITY_M_S2 * inputs.slope_rad.cos();
        let (sin_slope, _) = inputs.slope_rad.sin_cos();
        let (load_offset, load_stiffness, load_damping) = match inputs.load {
            Load::None => (0.0, 0.0, 0.0),
            Load::Constant { force_n } => (force_n, 0.0, 0.0),
            Load::Dynamometer {
                stiffness_n_m,
                damping_n_s_m,
                anchor_m,
            } => (stiffness_n_m * anchor_m, stiffness_n_m, damping_n_s_m),
        };
        let drive = match inputs.motor_kind {
            MotorKind::Ideal => Drive::Ideal,
            MotorKind::Dc => Drive::Dc(DcDrive::new(
                inputs.motor,
                r.eccentric_mass_kg * r.eccentricity_m.powi(2),
            )),
        };
        Model {
            unbalance: r.unbalance_kg_m(),
            frame_mass: r.oscillating_mass_kg,
            inv_chassis_mass: 1.0 / r.chassis_mass_kg,
            inv_rolling_mass: 1.0 / (r.chassis_mass_kg + r.wheel_inertia_kg),
            inv_frame_mass: 1.0 / r.oscillating_mass_kg,
            stiffness: r.spring_stiffness_n_m,
            damping: r.damping_n_s_m(),
            frame_gravity: -r.oscillating_mass_kg * GRAVITY_M_S2 * sin_slope,
            chassis_gravity: -r.chassis_mass_kg * GRAVITY_M_S2 * sin_slope,
            rolling_resistance: inputs.surface.mu_rolling * normal,
            kinetic_friction: inputs.surface.mu_kinetic * normal,
            limits: ContactLimits::new(
                inputs.clutch,
                normal,
                inputs.surface.mu_static,
                inputs.surface.mu_rolling,
            ),
            load_offset,
            load_stiffness,
            load_damping,
            drive,
            hold_chassis: inputs.hold_chassis,
        }
    }

    pub fn clamp_setpoint(&self, setpoint: f64) -> f64 {
        match self.drive {
            Drive::Ideal => setpoint.max(0.0),
            Drive::Dc(dc) => dc.clamp_setpoint(setpoint),
        }
    }

    pub fn is_ideal_drive(&self) -> bool {
        matches!(self.drive, Drive::Ideal)
    }

    #[inline(always)]
    fn transmitted_force(&self, y: &State) -> f64 {
        self.stiffness * y.xr + self.damping * y.vr
    }

    #[inline(always)]
    fn ground_demand(&self, y: &State, transmitted: f64) -> f64 {
        transmitted + self.load_offset - self.load_stiffness * y.x - self.load_damping * y.v
            + self.chassis_gravity
    }

    /// The chassis equation of `mode` as ẍ = (demand − friction)·(1/mass); chosen once
    /// per step so that the stages do not branch.
    #[inline(always)]
    fn chassis_law(&self, mode: ContactMode) -> ChassisLaw {
        let (friction, inv_mass) = match mode {
            ContactMode::Stuck => (0.0, 0.0),
            ContactMode::RollForward => (self.rolling_resistance, self.inv_rolling_mass),
            ContactMode::RollBackward => (-self.rolling_resistance, self.inv_rolling_mass),
            ContactMode::SlideForward => (self.kinetic_friction, self.inv_chassis_mass),
            ContactMode::SlideBackward => (-self.kinetic_friction, self.inv_chassis_mass),
        };
        ChassisLaw { friction, inv_mass }
    }

    /// Time derivative of the state under `law` with the rotor set-point `setpoint` (rad/s).
    #[inline(always)]
    fn rate(&self, y: &State, law: ChassisLaw, setpoint: f64, trig: Trig) -> State {
        let Trig {
            sin: sin_t,
            cos: cos_t,
        } = trig;
        let transmitted = self.transmitted_force(y);
        let demand = self.ground_demand(y, transmitted);
        let accel = (demand - law.friction) * law.inv_mass;
        let frame_force =
            self.unbalance * y.omega * y.omega * sin_t - transmitted + self.frame_gravity;
        let (frame_accel, omega_rate, torque_rate) = match self.drive {
            Drive::Ideal => (frame_force * self.inv_frame_mass, 0.0, 0.0),
            Drive::Dc(dc) => {
                let coupling = self.unbalance * cos_t;
                let shaft = dc.shaft_torque(y.torque, y.omega) - dc.friction * y.omega;
                let inv_det = 1.0 / (self.frame_mass * dc.inertia - coupling * coupling);
                let frame_accel = (frame_force * dc.inertia - coupling * shaft) * inv_det;
                let omega_rate = (self.frame_mass * shaft - coupling * frame_force) * inv_det;
                let torque_rate =
                    (dc.torque_demand(setpoint, y.omega) - y.torque) * dc.inv_time_constant;
                (frame_accel, omega_rate, torque_rate)
            }
        };
        State {
            x: y.v,
            v: accel,
            xr: y.vr,
            vr: frame_accel - accel,
            theta: y.omega,
            omega: omega_rate,
            torque: torque_rate,
            wheel_travel: 0.0,
            skid_travel: 0.0,
        }
    }

    /// Reported quantities at `y` (one extra evaluation; not on the integration path).
    pub fn derived(&self, y: &State, mode: ContactMode, setpoint: f64) -> Derived {
        self.derived_with(y, Trig::of(y.theta), mode, setpoint)
    }

    /// [`Model::derived`] with `trig` = sin/cos of `y.theta` already at hand.
    pub(crate) fn derived_with(
        &self,
        y: &State,
        trig: Trig,
        mode: ContactMode,
        setpoint: f64,
    ) -> Derived {
        let rate = self.rate(y, self.chassis_law(mode), setpoint, trig);
        let transmitted = self.transmitted_force(y);
        let motor_torque = match self.drive {
            Drive::Dc(dc) => dc.shaft_torque(y.torque, y.omega),
            Drive::Ideal => {
                // Holding ω constant takes exactly the eccentric reaction torque.
                let frame_accel = rate.v + rate.vr;
                self.unbalance * frame_accel * y.theta.cos()
            }
        };
        Derived {
            transmitted_force_n: transmitted,
            ground_demand_n: self.ground_demand(y, transmitted),
            chassis_accel_m_s2: rate.v,
            motor_torque_nm: motor_torque,
        }
    }

    /// One classic RK4 step. `trig` is sin/cos of `y.theta`; the stages' angles differ
    /// from it by a small δ, so no stage calls libm.
    #[inline(always)]
    fn rk4(&self, y: &State, trig: Trig, mode: ContactMode, setpoint: f64, h: f64) -> State {
        let law = self.chassis_law(mode);
        let k1 = self.rate(y, law, setpoint, trig);
        let y2 = y.add_scaled(&k1, 0.5 * h);
        let k2 = self.rate(&y2, law, setpoint, trig.advanced(y2.theta - y.theta));
        let y3 = y.add_scaled(&k2, 0.5 * h);
        let k3 = self.rate(&y3, law, setpoint, trig.advanced(y3.theta - y.theta));
        let y4 = y.add_scaled(&k3, h);
        let k4 = self.rate(&y4, law, setpoint, trig.advanced(y4.theta - y.theta));
        y.rk4_combine([&k1, &k2, &k3, &k4], h)
    }

    /// One RK4 step within `mode`, with the wheel and skid distances tallied.
    #[inline(always)]
    fn step_in_mode(
        &self,
        y: &State,
        trig: Trig,
        mode: ContactMode,
        setpoint: f64,
        h: f64,
    ) -> State {
        let mut end = self.rk4(y, trig, mode, setpoint, h);
        let travel = end.x - y.x;
        if mode.is_rolling() {
            end.wheel_travel += travel;
        } else if mode.is_sliding() {
            end.skid_travel += travel.abs();
        }
        end
    }

    /// How far `y` is from leaving `mode`: positive inside, negative once it has left.
    #[inline(always)]
    fn margin(&self, y: &State, mode: ContactMode) -> f64 {
        if self.hold_chassis {
            return f64::INFINITY;
        }
        match mode {
            ContactMode::Stuck => {
                let demand = self.ground_demand(y, self.transmitted_force(y));
                (self.limits.breakaway_forward - demand)
                    .min(demand + self.limits.breakaway_backward)
            }
            moving => moving.direction() * y.v,
        }
    }

    /// The contact mode that follows `mode` at an event, with `y` made exact (a chassis
    /// that has come to rest has zero velocity).
    fn next_mode(&self, y: &mut State, mode: ContactMode) -> ContactMode {
        let demand = self.ground_demand(y, self.transmitted_force(y));
        match mode {
            ContactMode::Stuck => {
                if demand >= 0.0 {
                    self.limits.forward_mode
                } else {
                    self.limits.backward_mode
                }
            }
            moving => {
                y.v = 0.0;
                match self.limits.mode_at_rest(demand) {
                    same if same == moving => ContactMode::Stuck,
                    next => next,
                }
            }
        }
    }

    /// The mode a chassis in `y` settles into when nothing is known about its history.
    pub fn initial_mode(&self, y: &State) -> ContactMode {
        if self.hold_chassis {
            return ContactMode::Stuck;
        }
        if y.v > 0.0 {
            self.limits.forward_mode
        } else if y.v < 0.0 {
            self.limits.backward_mode
        } else {
            self.limits
                .mode_at_rest(self.ground_demand(y, self.transmitted_force(y)))
        }
    }

    /// Whether the chassis may be in `mode` under this model's clutch (a clutch switch can
    /// leave the chassis in a mode the new clutch does not allow, e.g. rolling backward).
    pub fn allows(&self, mode: ContactMode) -> bool {
        mode == ContactMode::Stuck
            || !self.hold_chassis
                && (mode == self.limits.forward_mode || mode == self.limits.backward_mode)
    }

    /// Advances `y` by `steps` steps of `h` seconds, switching contact modes exactly
    /// where they change. Returns the number of switches.
    pub fn advance(
        &self,
        y: &mut State,
        mode: &mut ContactMode,
        setpoint: f64,
        h: f64,
        steps: usize,
    ) -> usize {
        self.advance_from(y, Trig::of(y.theta), mode, setpoint, h, steps)
    }

    /// [`Model::advance`] with `trig` = sin/cos of `y.theta` already at hand; it is then
    /// carried from step to step (no libm call at all).
    pub(crate) fn advance_from(
        &self,
        y: &mut State,
        mut trig: Trig,
        mode: &mut ContactMode,
        setpoint: f64,
        h: f64,
        steps: usize,
    ) -> usize {
        if self.stays_put(y, trig, *mode, setpoint, h) {
            return 0;
        }
        let mut events = 0;
        for _ in 0..steps {
            events += self.advance_one(y, &mut trig, mode, setpoint, h);
        }
        events
    }

    /// Whether `y` is a fixed point of the step, bit for bit: every rate is zero, so
    /// each RK4 stage sees `y` itself and adds nothing, and no contact event is due. A
    /// robot parked with its rotor stopped is one; skipping its steps (the most of a
    /// parked fleet's simulation) gives exactly the state stepping would. Signed zeros
    /// are checked too: `-0 + 0` is `+0`, so such a state would change its bits.
    #[inline(always)]
    fn stays_put(&self, y: &State, trig: Trig, mode: ContactMode, setpoint: f64, h: f64) -> bool {
        // The rates of x, x_r and θ are these speeds: a moving robot is told at once,
        // without evaluating the rest.
        if y.v != 0.0 || y.vr != 0.0 || y.omega != 0.0 {
            return false;
        }
        let k = self.rate(y, self.chassis_law(mode), setpoint, trig);
        let rates = [k.x, k.v, k.xr, k.vr, k.theta, k.omega, k.torque];
        if rates.iter().any(|r| *r != 0.0) {
            return false;
        }
        let same = |a: f64, b: f64| a.to_bits() == b.to_bits();
        let stepped = y.add_scaled(&k, h);
        let turned = trig.advanced(0.0);
        same(stepped.x, y.x)
            && same(stepped.v, y.v)
            && same(stepped.xr, y.xr)
            && same(stepped.vr, y.vr)
            && same(stepped.theta, y.theta)
            && same(stepped.omega, y.omega)
            && same(stepped.torque, y.torque)
            // The distances tallied after a step add `x - x`, which is +0.
            && same(y.wheel_travel + 0.0, y.wheel_travel)
            && same(y.skid_travel + 0.0, y.skid_travel)
            && same(turned.sin, trig.sin)
            && same(turned.cos, trig.cos)
            && self.margin(y, mode) >= 0.0
    }

    fn advance_one(
        &self,
        y: &mut State,
        trig: &mut Trig,
        mode: &mut ContactMode,
        setpoint: f64,
        h: f64,
    ) -> usize {
        let mut remaining = h;
        let mut events = 0;
        while events < MAX_EVENTS_PER_STEP {
            let end = self.step_in_mode(y, *trig, *mode, setpoint, remaining);
            let end_margin = self.margin(&end, *mode);
            if end_margin >= 0.0 {
                *trig = trig.advanced(end.theta - y.theta);
                *y = end;
                return events;
            }
            let at = self.locate_event(y, *trig, *mode, setpoint, remaining, end_margin);
            let before = y.theta;
            *y = self.step_in_mode(y, *trig, *mode, setpoint, at);
            *trig = trig.advanced(y.theta - before);
            *mode = self.next_mode(y, *mode);
            events += 1;
            remaining -= at;
            if remaining <= EVENT_TIME_TOLERANCE_S {
                return events;
            }
        }
        let end = self.step_in_mode(y, *trig, *mode, setpoint, remaining);
        *trig = trig.advanced(end.theta - y.theta);
        *y = end;
        events
    }

    /// The time within `(0, h]` at which the margin crosses zero, located by the Illinois
    /// variant of regula falsi on RK4 sub-steps from `y`. Returns the side just past the
    /// crossing so that the next mode starts where it is valid.
    fn locate_event(
        &self,
        y: &State,
        trig: Trig,
        mode: ContactMode,
        setpoint: f64,
        h: f64,
        end_margin: f64,
    ) -> f64 {
        let (mut lo, mut g_lo) = (0.0, self.margin(y, mode).max(f64::MIN_POSITIVE));
        let (mut hi, mut g_hi) = (h, end_margin);
        let mut last_side = 0i8;
        for _ in 0..100 {
            if hi - lo <= EVENT_TIME_TOLERANCE_S {
                break;
            }
            let mut s = (lo * g_hi - hi * g_lo) / (g_hi - g_lo);
            if !(s > lo && s < hi) {
                s = 0.5 * (lo + hi);
            }
            let g = self.margin(&self.rk4(y, trig, mode, setpoint, s), mode);
            if g < 0.0 {
                hi = s;
                g_hi = g;
                if last_side == -1 {
                    g_lo *= 0.5;
                }
                last_side = -1;
            } else {
                lo = s;
                g_lo = g.max(f64::MIN_POSITIVE);
                if last_side == 1 {
                    g_hi *= 0.5;
                }
                last_side = 1;
            }
        }
        hi
    }
}
