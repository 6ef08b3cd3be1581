//! The continuous state the integrator advances.

/// Everything that evolves continuously, with the paper's symbols.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct State {
    /// Chassis position `x`, positive forward.
    pub x: f64,
    /// Chassis velocity `ẋ`.
    pub v: f64,
    /// Inner-frame stroke relative to the chassis `x_r`.
    pub xr: f64,
    /// Its rate `ẋ_r`.
    pub vr: f64,
    /// Rotor angle `θ` (ωt at a constant speed).
    pub theta: f64,
    /// Rotor angular speed `ω`, rad/s.
    pub omega: f64,
    /// Drive torque of the DC motor: its controller's demand, lagged; the power limit cuts
    /// it further at the shaft.
    pub torque: f64,
    /// Distance the wheels have rolled (what a wheel encoder counts), signed. This and
    /// `skid_travel` are tallied from Δx after each step, not integrated.
    pub wheel_travel: f64,
    /// Distance skidded with the wheels locked by a clutch, always growing: with a
    /// one-way clutch this is the back-slip.
    pub skid_travel: f64,
}

impl State {
    /// `self + h·rate`, field by field.
    #[inline(always)]
    pub(crate) fn add_scaled(&self, rate: &State, h: f64) -> State {
        State {
            x: self.x + h * rate.x,
            v: self.v + h * rate.v,
            xr: self.xr + h * rate.xr,
            vr: self.vr + h * rate.vr,
            theta: self.theta + h * rate.theta,
            omega: self.omega + h * rate.omega,
            torque: self.torque + h * rate.torque,
            wheel_travel: self.wheel_travel,
            skid_travel: self.skid_travel,
        }
    }

    /// The classic RK4 combination `self + h/6·(k1 + 2k2 + 2k3 + k4)`.
    #[inline(always)]
    pub(crate) fn rk4_combine(&self, k: [&State; 4], h: f64) -> State {
        let w = h / 6.0;
        let f = |a: f64, b: f64, c: f64, d: f64| w * (a + 2.0 * b + 2.0 * c + d);
        let [k1, k2, k3, k4] = k;
        State {
            x: self.x + f(k1.x, k2.x, k3.x, k4.x),
            v: self.v + f(k1.v, k2.v, k3.v, k4.v),
            xr: self.xr + f(k1.xr, k2.xr, k3.xr, k4.xr),
            vr: self.vr + f(k1.vr, k2.vr, k3.vr, k4.vr),
            theta: self.theta + f(k1.theta, k2.theta, k3.theta, k4.theta),
            omega: self.omega + f(k1.omega, k2.omega, k3.omega, k4.omega),
            torque: self.torque + f(k1.torque, k2.torque, k3.torque, k4.torque),
            wheel_travel: self.wheel_travel,
            skid_travel: self.skid_travel,
        }
    }
}
