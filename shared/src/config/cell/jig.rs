//! `[jig]`: the soft jig (ring, dome, bed, membrane friction, jam threshold).

use super::{ATMOSPHERE_KPA, CellConfig};
use crate::config::{Check, ConfigError};
use serde::{Deserialize, Serialize};

/// The jig: glass beads in a silicone membrane inside a rigid ring.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct JigConfig {
    /// The jig frame's origin (centre of the ring's top plane) in the world frame, mm.
    pub position_mm: [f64; 3],
    /// Inner radius of the rigid ring, mm.
    pub ring_radius_mm: f64,
    /// Curvature radius of the membrane's free surface, mm (paper: about 60 mm).
    pub dome_radius_mm: f64,
    /// Thickness of the bead bed under the dome's apex, mm: no cavity may be deeper.
    pub bed_thickness_mm: f64,
    /// Friction coefficient of the silicone membrane (paper: 1.97 in sliding tests).
    pub membrane_friction: f64,
    /// Gauge pressure at or below which the jig counts as jammed, kPa (paper: about −90 kPa).
    pub jam_threshold_kpa: f64,
}

impl Default for JigConfig {
    fn default() -> Self {
        Self {
            position_mm: [450.0, 0.0, 0.0],
            ring_radius_mm: 55.0,
            dome_radius_mm: 60.0,
            bed_thickness_mm: 45.0,
            membrane_friction: 1.97,
            jam_threshold_kpa: -90.0,
        }
    }
}

impl JigConfig {
    /// Checks the section against its physical meaning (and the sections it depends on).
    pub(super) fn validate(&self, c: &Check, _cell: &CellConfig) -> Result<(), ConfigError> {
        let j = self;
        c.finite_all("jig.position_mm", &j.position_mm)?;
        c.positive("jig.ring_radius_mm", j.ring_radius_mm)?;
        c.positive("jig.dome_radius_mm", j.dome_radius_mm)?;
        c.that(
            j.dome_radius_mm >= j.ring_radius_mm,
            "jig.dome_radius_mm",
            j.dome_radius_mm,
            "must be at least jig.ring_radius_mm (a dome cannot be narrower than its ring)",
        )?;
        c.positive("jig.bed_thickness_mm", j.bed_thickness_mm)?;
        c.positive("jig.membrane_friction", j.membrane_friction)?;
        c.that(
            j.jam_threshold_kpa.is_finite() && j.jam_threshold_kpa < 0.0,
            "jig.jam_threshold_kpa",
            j.jam_threshold_kpa,
            "a gauge pressure below atmosphere (< 0 kPa) is needed to jam",
        )?;
        c.that(
            j.jam_threshold_kpa > -ATMOSPHERE_KPA,
            "jig.jam_threshold_kpa",
            j.jam_threshold_kpa,
            "is at or below absolute vacuum (−101.325 kPa gauge) and can never be reached",
        )?;
        Ok(())
    }
}
