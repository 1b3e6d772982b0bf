//! The driver against the twin's pneumatic model, in simulated time (no network).

use crate::driver::{Driver, DriverConfig, Valves};
use softjig_shared::config::CellConfig;
use softjig_shared::{VacuumAction, VacuumCommand, VacuumFault, VacuumPhase};
use softjig_simcell::pneumatics::{PneumaticParams, Pneumatics};

const TICK_NS: u64 = 10_000_000;

fn cfg() -> DriverConfig {
    DriverConfig::from_cell(&CellConfig::default())
}

fn cmd(id: u64, action: VacuumAction) -> VacuumCommand {
    VacuumCommand {
        command_id: id,
        action,
    }
}

/// The driver and the model, stepping together every 10 ms.
struct Rig {
    driver: Driver,
    model: Pneumatics,
    now: u64,
}

impl Rig {
    fn new(params: PneumaticParams) -> Self {
        Self {
            driver: Driver::new(cfg()),
            model: Pneumatics::new(params),
            now: 0,
        }
    }

    fn tick(&mut self) -> Valves {
        self.now += TICK_NS;
        self.model.step(TICK_NS as f64 * 1e-9);
        let v = self.driver.update(self.model.pressure_pa, self.now);
        self.model.vacuum_valve = v.vacuum;
        self.model.reset_valve = v.reset;
        v
    }

    fn command(&mut self, action: VacuumAction) {
        self.driver.command(&cmd(self.now, action), self.now);
        let v = self.driver.valves();
        self.model.vacuum_valve = v.vacuum;
        self.model.reset_valve = v.reset;
    }

    /// Ticks until `phase` (or panics after `limit_s`); returns the time it took, s.
    fn until(&mut self, phase: VacuumPhase, limit_s: f64) -> f64 {
        let start = self.now;
        while self.driver.phase() != phase {
            self.tick();
            assert!(
                (self.now - start) as f64 * 1e-9 < limit_s,
                "no {phase:?} within {limit_s} s: {:?}",
                self.driver.state(self.now, None)
            );
        }
        (self.now - start) as f64 * 1e-9
    }
}

#[test]
fn the_reset_pulse_lasts_its_configured_time_then_vents() {
    let mut rig = Rig::new(PneumaticParams::default());
    rig.command(VacuumAction::Reset);
    assert!(rig.driver.valves().reset && !rig.driver.valves().vacuum);
    let mut on_ns = 0;
    while rig.driver.phase() == VacuumPhase::Resetting {
        if rig.tick().reset {
            on_ns += TICK_NS;
        }
    }
    let pulse = cfg().reset_pulse_ns;
    assert!(
        on_ns.abs_diff(pulse) <= TICK_NS,
        "reset valve on for {on_ns} ns, configured {pulse} ns"
    );
    assert!(
        rig.model.pressure_pa > 10_000.0,
        "the pulse pressurised the bag"
    );
    assert_eq!(rig.driver.phase(), VacuumPhase::Vented);
    assert_eq!(rig.driver.valves(), Valves::default());
}

#[test]
fn jam_reaches_the_threshold_then_settles_into_jammed() {
    let mut rig = Rig::new(PneumaticParams::default());
    rig.command(VacuumAction::Jam);
    let to_settling = rig.until(VacuumPhase::Settling, 10.0);
    // The model's analytic time from 0 to −90 kPa: 0.6 s · ln(95/5).
    assert!(
        (to_settling - 0.6 * 19f64.ln()).abs() < 0.02,
        "{to_settling}"
    );
    assert!(
        !rig.driver.state(rig.now, None).jammed,
        "not jammed before the settle time"
    );
    let settle = rig.until(VacuumPhase::Jammed, 5.0);
    assert!(
        (settle - cfg().settle_ns as f64 * 1e-9).abs() <= 0.011,
        "{settle}"
    );
    let s = rig.driver.state(rig.now, None);
    assert!(s.jammed && s.fault == VacuumFault::None && s.vacuum_valve && !s.reset_valve);
    // It stays jammed while nothing leaks.
    for _ in 0..300 {
        rig.tick();
    }
    assert!(rig.driver.state(rig.now, None).jammed);
}

#[test]
fn settling_uses_the_hysteresis_band() {
    let mut d = Driver::new(cfg());
    d.command(&cmd(1, VacuumAction::Jam), 0);
    d.update(-90_500.0, 10);
    assert_eq!(d.phase(), VacuumPhase::Settling);
    d.update(-86_000.0, 20); // above the threshold, inside threshold + 5 kPa
    assert_eq!(
        d.phase(),
        VacuumPhase::Settling,
        "noise inside the band does not restart"
    );
    d.update(-84_000.0, 30); // above threshold + hysteresis
    assert_eq!(d.phase(), VacuumPhase::Evacuating);
}

#[test]
fn a_pump_that_cannot_reach_the_threshold_times_out() {
    let mut rig = Rig::new(PneumaticParams {
        pump_pa: -80_000.0,
        ..PneumaticParams::default()
    });
    rig.command(VacuumAction::Jam);
    let t = rig.until(VacuumPhase::Fault, 10.0);
    let s = rig.driver.state(rig.now, None);
    assert_eq!(s.fault, VacuumFault::ThresholdTimeout);
    assert!(!s.jammed);
    assert!((t - cfg().timeout_ns as f64 * 1e-9).abs() <= 0.011, "{t}");
    assert!(s.reason.as_str().contains("not reached"), "{}", s.reason);
}

#[test]
fn a_leak_while_jammed_is_a_fault() {
    let mut rig = Rig::new(PneumaticParams::default());
    rig.command(VacuumAction::Jam);
    rig.until(VacuumPhase::Jammed, 10.0);
    for _ in 0..100 {
        rig.tick();
    }
    rig.model.leak_pa_s = 20_000.0;
    let t = rig.until(VacuumPhase::Fault, 5.0);
    let s = rig.driver.state(rig.now, None);
    assert_eq!(s.fault, VacuumFault::Leak);
    assert!(!s.jammed);
    assert!(t < 0.6, "leak caught after {t} s");
}

#[test]
fn a_slow_drift_below_the_leak_rate_is_not_a_leak() {
    let mut rig = Rig::new(PneumaticParams::default());
    rig.command(VacuumAction::Jam);
    rig.until(VacuumPhase::Jammed, 10.0);
    rig.model.leak_pa_s = 1_000.0; // equilibrium rises by 0.6 kPa, rate ≤ 1 kPa/s < 3 kPa/s
    for _ in 0..500 {
        rig.tick();
    }
    assert!(rig.driver.state(rig.now, None).jammed);
}

#[test]
fn a_sensor_out_of_range_is_a_fault_and_never_jammed() {
    let mut d = Driver::new(cfg());
    d.command(&cmd(1, VacuumAction::Jam), 0);
    d.update(-95_000.0, 10);
    d.update(-95_000.0, 600_000_000);
    assert!(d.state(0, None).jammed);
    d.update(-150_000.0, 610_000_000);
    let s = d.state(0, None);
    assert_eq!((s.fault, s.jammed), (VacuumFault::SensorOutOfRange, false));
    assert!(s.reason.as_str().contains("-150.0 kPa"), "{}", s.reason);
    d.update(f64::NAN, 620_000_000);
    assert_eq!(d.state(0, None).fault, VacuumFault::SensorOutOfRange);
}

#[test]
fn a_lost_connection_is_a_fault_until_a_new_command() {
    let mut rig = Rig::new(PneumaticParams::default());
    rig.command(VacuumAction::Jam);
    rig.until(VacuumPhase::Jammed, 10.0);
    rig.driver.connection_lost("reset by peer", rig.now);
    let s = rig.driver.state(rig.now, None);
    assert_eq!(
        (s.fault, s.jammed, s.phase),
        (VacuumFault::ConnectionLost, false, VacuumPhase::Fault)
    );
    // Reconnected: good readings do not clear the fault.
    for _ in 0..200 {
        rig.tick();
    }
    assert!(
        !rig.driver.state(rig.now, None).jammed,
        "no false jammed after reconnecting"
    );
    rig.command(VacuumAction::Jam);
    rig.until(VacuumPhase::Jammed, 10.0);
    assert_eq!(rig.driver.state(rig.now, None).fault, VacuumFault::None);
}

#[test]
fn release_vents_and_hold_keeps_the_valves() {
    let mut rig = Rig::new(PneumaticParams::default());
    rig.command(VacuumAction::Jam);
    rig.until(VacuumPhase::Jammed, 10.0);
    rig.command(VacuumAction::Hold);
    assert_eq!(rig.driver.phase(), VacuumPhase::Jammed);
    assert!(rig.driver.valves().vacuum);
    rig.command(VacuumAction::Release);
    assert_eq!(rig.driver.valves(), Valves::default());
    for _ in 0..300 {
        rig.tick();
    }
    assert!(rig.model.pressure_pa.abs() < 500.0);
    assert!(!rig.driver.state(rig.now, None).jammed);
}

/// The re-simulation (`vacuum replay`) against the driver's own run on the model, taped as a bag
/// holds it: a state per tick, the commands logged as they are sent.
mod replay {
    use super::*;
    use crate::replay::resimulate;
    use softjig_shared::bag::BagMessage;
    use softjig_shared::topics::{Topic, VacuumCommands, VacuumStates};

    /// Reset, jam, a leak that faults it, a lost connection, and a release that clears it.
    /// As the service does: a command is taken, then read, decided and published at once.
    fn taped() -> Vec<BagMessage> {
        let mut rig = Rig::new(PneumaticParams::default());
        let mut bag = Vec::new();
        let mut id = 0;
        let mut command = |rig: &mut Rig, bag: &mut Vec<BagMessage>, action| {
            id += 1;
            rig.now += 1_000_000;
            let c = cmd(id, action);
            bag.push(BagMessage::of(
                VacuumCommands::INFO.name,
                rig.now - 200_000,
                &c,
            ));
            rig.driver.command(&c, rig.now);
            let v = rig.driver.update(rig.model.pressure_pa, rig.now);
            rig.model.vacuum_valve = v.vacuum;
            rig.model.reset_valve = v.reset;
            let s = rig.driver.state(rig.now, None);
            bag.push(BagMessage::of(
                VacuumStates::INFO.name,
                rig.now + 100_000,
                &s,
            ));
        };
        let tick = |rig: &mut Rig, bag: &mut Vec<BagMessage>, n: usize| {
            for _ in 0..n {
                rig.tick();
                let s = rig.driver.state(rig.now, None);
                bag.push(BagMessage::of(
                    VacuumStates::INFO.name,
                    rig.now + 100_000,
                    &s,
                ));
            }
        };
        command(&mut rig, &mut bag, VacuumAction::Reset);
        tick(&mut rig, &mut bag, 60);
        command(&mut rig, &mut bag, VacuumAction::Jam);
        tick(&mut rig, &mut bag, 300);
        rig.model.leak_pa_s = 20_000.0;
        tick(&mut rig, &mut bag, 100);
        rig.model.leak_pa_s = 0.0;
        command(&mut rig, &mut bag, VacuumAction::Jam);
        tick(&mut rig, &mut bag, 50);
        rig.now += TICK_NS;
        rig.driver
            .connection_lost("no connection to 127.0.0.1:1", rig.now);
        let s = rig.driver.state(rig.now, None);
        bag.push(BagMessage::of(
            VacuumStates::INFO.name,
            rig.now + 100_000,
            &s,
        ));
        command(&mut rig, &mut bag, VacuumAction::Release);
        tick(&mut rig, &mut bag, 50);
        bag
    }

    #[test]
    fn a_taped_driver_re_simulates_to_the_same_states() {
        let bag = taped();
        let faults: Vec<VacuumFault> = bag
            .iter()
            .filter_map(|m| m.value::<softjig_shared::VacuumState>().ok())
            .map(|s| s.fault)
            .collect();
        // The tape has what it is meant to: a leak, then a lost connection.
        assert!(faults.contains(&VacuumFault::Leak));
        assert!(faults.contains(&VacuumFault::ConnectionLost));
        let c = resimulate(&CellConfig::default(), &bag).expect("re-simulates");
        assert!(c.identical(), "{:?}", c.differences);
        assert_eq!((c.commands, c.compared), (4, 565));
    }

    #[test]
    fn a_changed_threshold_is_named_where_it_changes_a_decision() {
        let mut cell = CellConfig::default();
        cell.io.leak_rate_kpa_s = 100.0;
        let c = resimulate(&cell, &taped()).expect("re-simulates");
        assert!(!c.identical());
        assert!(
            c.differences[0]
                .fields
                .iter()
                .any(|f| f.starts_with("fault: \"Leak\" → ") || f.starts_with("phase: ")),
            "{:?}",
            c.differences
        );
        let none: Vec<BagMessage> = taped()
            .into_iter()
            .filter(|m| m.topic != VacuumStates::INFO.name)
            .collect();
        let e = resimulate(&CellConfig::default(), &none).unwrap_err();
        assert!(e.contains("no vacuum state"), "{e}");
    }
}
