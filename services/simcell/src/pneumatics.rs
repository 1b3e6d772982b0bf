//! The jig's pneumatics: a first-order model of the bead bag's gauge pressure.
//!
//! The vacuum valve is a 3/2 valve: ON connects the bag to the pump, OFF vents it to
//! atmosphere. The reset valve connects a small positive-pressure supply. With `target` the
//! pressure the open path drives towards and `tau` its time constant,
//! `dp/dt = (target − p) / tau + leak`, integrated exactly between updates
//! (`p ← target_eff + (p − target_eff)·e^(−dt/tau)`, `target_eff = target + leak·tau`).
//! A leak (an inflow of air, Pa/s) shifts the pump's equilibrium up by `leak·tau`.
//!
//! Defaults: the pump reaches −95 kPa (the paper's jig jams at about −90 kPa) with a 0.6 s
//! time constant (≈ 1.7 s from atmosphere to −90 kPa), venting takes 0.3 s, the reset supply
//! is +30 kPa with 0.15 s. Limits: one lumped volume, no valve delays, no temperature effects.

/// Parameters of the model (Pa, s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PneumaticParams {
    /// The pump's ultimate gauge pressure, Pa.
    pub pump_pa: f64,
    /// Time constant towards the pump, s.
    pub tau_pump_s: f64,
    /// The reset supply's gauge pressure, Pa.
    pub supply_pa: f64,
    /// Time constant towards the supply, s.
    pub tau_supply_s: f64,
    /// Time constant of venting to atmosphere, s.
    pub tau_vent_s: f64,
}

impl Default for PneumaticParams {
    fn default() -> Self {
        Self {
            pump_pa: -95_000.0,
            tau_pump_s: 0.6,
            supply_pa: 30_000.0,
            tau_supply_s: 0.15,
            tau_vent_s: 0.3,
        }
    }
}

/// The bag's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pneumatics {
    /// Parameters.
    pub params: PneumaticParams,
    /// Gauge pressure, Pa.
    pub pressure_pa: f64,
    /// The vacuum valve (to the pump when on, vented when off).
    pub vacuum_valve: bool,
    /// The reset (positive-pressure) valve.
    pub reset_valve: bool,
    /// Injected leak: air flowing into the bag, Pa/s.
    pub leak_pa_s: f64,
}

impl Pneumatics {
    /// At atmosphere, valves closed, no leak.
    pub fn new(params: PneumaticParams) -> Self {
        Self {
            params,
            pressure_pa: 0.0,
            vacuum_valve: false,
            reset_valve: false,
            leak_pa_s: 0.0,
        }
    }

    /// Advances the model by `dt_s`.
    pub fn step(&mut self, dt_s: f64) {
        if dt_s <= 0.0 {
            return;
        }
        let p = &self.params;
        let (target, tau) = match (self.vacuum_valve, self.reset_valve) {
            (false, true) => (p.supply_pa, p.tau_supply_s),
            (true, false) => (p.pump_pa, p.tau_pump_s),
            // Both open: the supply blows into the pump line; halfway, the faster of the two.
            (true, true) => (
                0.5 * (p.pump_pa + p.supply_pa),
                p.tau_supply_s.min(p.tau_pump_s),
            ),
            (false, false) => (0.0, p.tau_vent_s),
        };
        let target = target + self.leak_pa_s * tau;
        self.pressure_pa = target + (self.pressure_pa - target) * (-dt_s / tau).exp();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pump_reaches_the_jamming_pressure_in_the_documented_time() {
        let mut m = Pneumatics::new(PneumaticParams::default());
        m.vacuum_valve = true;
        let mut t = 0.0;
        while m.pressure_pa > -90_000.0 {
            m.step(0.001);
            t += 0.001;
            assert!(t < 10.0);
        }
        // Analytic: tau · ln(95 / 5) = 0.6 · 2.944 = 1.767 s.
        assert!((t - 0.6 * (95.0_f64 / 5.0).ln()).abs() < 0.002, "{t}");
        // Step size does not matter: the integration is exact.
        let mut coarse = Pneumatics::new(PneumaticParams::default());
        coarse.vacuum_valve = true;
        coarse.step(t);
        assert!((coarse.pressure_pa - m.pressure_pa).abs() < 1e-6 * 95_000.0);
    }

    #[test]
    fn a_leak_raises_the_equilibrium_and_venting_returns_to_atmosphere() {
        let mut m = Pneumatics::new(PneumaticParams::default());
        m.vacuum_valve = true;
        m.leak_pa_s = 10_000.0;
        m.step(20.0);
        assert!((m.pressure_pa - (-95_000.0 + 10_000.0 * 0.6)).abs() < 1.0);
        m.vacuum_valve = false;
        m.leak_pa_s = 0.0;
        m.step(5.0);
        assert!(m.pressure_pa.abs() < 1.0);
    }
}
