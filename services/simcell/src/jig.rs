//! The jig's membrane as a height field over the ring (jig frame, 1 mm grid).
//!
//! **Model.** Unjammed, the bead bed is soft: a stamp pressed into it pushes the surface down
//! to the stamp's lower surface (the planner's filleted pyramid, so fillets are included); where
//! nothing presses, the surface recovers toward the dome with time constant
//! `twin.recover_time_ms`. When the pressure falls to the jam threshold the surface freezes;
//! at that moment a fraction `twin.springback_fraction` of the local imprint depth springs back
//! and Gaussian surface noise of σ = `twin.surface_noise_mm` is added (seeded), correlated over
//! `twin.surface_noise_correlation_mm` (white noise smoothed by a Gaussian of that σ and rescaled
//! to σ: the 1 mm membrane over 1 mm beads cannot wrinkle node by node). A gauge pressure
//! above `twin.reset_pressure_kpa` (the positive-pressure reset) restores the dome.
//!
//! **Limits.** Beads displaced by the stamp vanish (no bulge around the imprint); the bed
//! responds instantly to the stamp; the membrane is a height field, so undercuts cannot form.

use softjig_model::jig::{Grid, Jig};
use softjig_shared::config::CellConfig;
use softjig_shared::rng::Rng;

/// The membrane's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Soft: follows the stamp, recovers when it leaves.
    Soft,
    /// Jammed: frozen.
    Jammed,
}

/// The membrane.
#[derive(Debug, Clone)]
pub struct JigModel {
    /// The planner's jig (dome, stamp geometry).
    pub jig: Jig,
    /// The surface heights, jig frame, m (same grid layout as the planner's stamp grid).
    pub surface: Grid,
    dome: Vec<f64>,
    /// Soft or jammed.
    pub phase: Phase,
    springback: f64,
    noise: f64,
    noise_corr_nodes: f64,
    recover_s: f64,
    reset_kpa: f64,
    jam_kpa: f64,
    rng: Rng,
}

impl JigModel {
    /// The undisturbed dome, from the cell's `[jig]`, `[stamp]` and `[twin]`.
    pub fn new(cell: &CellConfig) -> Self {
        let jig = Jig::from_config(cell, 1e-3);
        let g = &jig.stamp_grid;
        let surface = Grid::tabulate(g.half, g.step, |x, y| jig.dome(x, y));
        let t = &cell.twin;
        let noise_corr_nodes = t.surface_noise_correlation_mm * 1e-3 / g.step;
        Self {
            dome: surface.z.clone(),
            surface,
            jig,
            phase: Phase::Soft,
            springback: t.springback_fraction,
            noise: t.surface_noise_mm * 1e-3,
            noise_corr_nodes,
            recover_s: t.recover_time_ms * 1e-3,
            reset_kpa: t.reset_pressure_kpa,
            jam_kpa: cell.jig.jam_threshold_kpa,
            rng: Rng::new(t.seed ^ 0x4A16),
        }
    }

    /// The surface height at (x, y), jig frame, m.
    pub fn height(&self, x: f64, y: f64) -> f64 {
        self.surface.at(x, y)
    }

    /// Advances by `dt` (s) at gauge pressure `pressure_kpa`, with the stamp's apex (lowest
    /// point, jig frame, axis vertical) at `stamp`, if it is over the jig.
    pub fn step(&mut self, dt: f64, pressure_kpa: f64, stamp: Option<[f64; 3]>) {
        if pressure_kpa >= self.reset_kpa {
            self.surface.z.copy_from_slice(&self.dome);
            self.phase = Phase::Soft;
            return;
        }
        let jammed = pressure_kpa <= self.jam_kpa;
        match (self.phase, jammed) {
            (Phase::Jammed, true) => return,
            (Phase::Soft, true) => {
                self.press(stamp);
                self.jam();
                return;
            }
            (Phase::Jammed, false) => self.phase = Phase::Soft,
            (Phase::Soft, false) => {}
        }
        let k = 1.0 - (-dt / self.recover_s).exp();
        for (z, d) in self.surface.z.iter_mut().zip(&self.dome) {
            *z += (d - *z) * k;
        }
        self.press(stamp);
    }

    /// Presses the stamp with its apex at `apex` (jig frame) into the soft bed and jams it
    /// there: a stamped cavity in one call, for the campaign, the probes and the tests.
    pub fn press_and_jam(&mut self, apex: [f64; 3]) {
        self.step(0.01, 0.0, Some(apex));
        self.step(0.01, self.jam_kpa - 5.0, None);
    }

    /// Pushes the surface down to the stamp's lower surface.
    fn press(&mut self, stamp: Option<[f64; 3]>) {
        let Some([ax, ay, az]) = stamp else {
            return;
        };
        if ax.abs() > self.surface.half || ay.abs() > self.surface.half {
            return; // not over the jig
        }
        let n = self.surface.n;
        for i in 0..n {
            for j in 0..n {
                let (x, y) = (self.surface.coord(j), self.surface.coord(i));
                let s = az + self.jig.stamp_grid.at(x - ax, y - ay);
                let z = &mut self.surface.z[i * n + j];
                if s < *z {
                    *z = s;
                }
            }
        }
    }

    /// Freezes the surface: springback and noise.
    fn jam(&mut self) {
        let noise = self.noise_field();
        for ((z, d), e) in self.surface.z.iter_mut().zip(&self.dome).zip(noise) {
            *z += self.springback * (d - *z) + self.noise * e;
        }
        self.phase = Phase::Jammed;
    }

    /// Unit-variance noise over the grid, correlated over `noise_corr_nodes`
    /// ([`softjig_model::jig::correlated_noise`]).
    fn noise_field(&mut self) -> Vec<f64> {
        softjig_model::jig::correlated_noise(self.surface.n, self.noise_corr_nodes, &mut self.rng)
    }

    /// The surface as a triangle mesh (jig frame, m), every `stride` grid nodes.
    pub fn mesh(&self, stride: usize) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
        let n = self.surface.n;
        let idx: Vec<usize> = (0..n).step_by(stride.max(1)).collect();
        let m = idx.len();
        let mut v = Vec::with_capacity(m * m);
        for &i in &idx {
            for &j in &idx {
                v.push([
                    self.surface.coord(j),
                    self.surface.coord(i),
                    self.surface.z[i * n + j],
                ]);
            }
        }
        let t = softjig_model::jig::grid_triangles(m);
        (v, t)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamped_and_jammed_cavity_matches_the_stamp_within_springback_and_noise() {
        let cell = CellConfig::default();
        let mut m = JigModel::new(&cell);
        let d = 0.02;
        let apex = m.jig.apex(d);
        // Press to D while soft, then evacuate.
        m.step(0.01, 0.0, Some([apex.x, apex.y, apex.z]));
        m.step(0.01, -95.0, Some([apex.x, apex.y, apex.z]));
        assert_eq!(m.phase, Phase::Jammed);
        let (sb, sigma) = (
            cell.twin.springback_fraction,
            cell.twin.surface_noise_mm * 1e-3,
        );
        let (mut sum2, mut n) = (0.0, 0);
        for k in 0..400 {
            let (x, y) = ((k % 20) as f64 * 2e-3 - 0.02, (k / 20) as f64 * 2e-3 - 0.02);
            let planned = m.jig.surface_cf(d, x, y).0 + apex.z;
            let dome = m.jig.dome(x, y);
            let expected = planned + sb * (dome - planned);
            let r = m.height(x, y) - expected;
            assert!(r.abs() < 5.0 * sigma + 1e-4, "({x}, {y}): {r}");
            sum2 += r * r;
            n += 1;
        }
        let rms = (sum2 / n as f64).sqrt();
        assert!(
            (rms - sigma).abs() < 0.5 * sigma,
            "noise rms {rms} vs {sigma}"
        );
        // Jammed, the stamp leaving changes nothing; the reset restores the dome.
        let before = m.height(0.0, 0.0);
        m.step(1.0, -95.0, None);
        assert_eq!(m.height(0.0, 0.0), before);
        m.step(0.01, 30.0, None);
        assert!((m.height(0.0, 0.0) - m.jig.dome_top).abs() < 1e-9);
    }

    #[test]
    fn unjammed_membrane_recovers_when_the_stamp_leaves() {
        let cell = CellConfig::default();
        let mut m = JigModel::new(&cell);
        let apex = m.jig.apex(0.015);
        m.step(0.01, 0.0, Some([apex.x, apex.y, apex.z]));
        assert!(m.height(0.0, 0.0) < m.jig.dome_top - 0.014);
        let tau = cell.twin.recover_time_ms * 1e-3;
        for _ in 0..100 {
            m.step(tau / 20.0, 0.0, None);
        }
        // Five time constants: within 1 % of the 15 mm imprint.
        assert!((m.jig.dome_top - m.height(0.0, 0.0)).abs() < 0.015 * 0.01);
    }
}
