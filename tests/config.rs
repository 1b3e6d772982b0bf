//! Config: the shipped files load; every rejected case names its file, field and value.

use softjig_shared::config::{CellConfig, ConfigError, PartCatalog, PartConfig, Topology};
use softjig_tests::{TempDir, workspace_root};

fn cell_error(text: &str) -> ConfigError {
    let dir = TempDir::new("cfg");
    let path = dir.write("cell.toml", text);
    let err = CellConfig::load(&path).expect_err("must be rejected");
    assert!(
        err.to_string().contains(&path.display().to_string()),
        "error must name the file: {err}"
    );
    err
}

fn part_error(text: &str) -> ConfigError {
    let dir = TempDir::new("part");
    let path = dir.write("p.toml", text);
    let err = PartConfig::load(&path).expect_err("must be rejected");
    assert!(
        err.to_string().contains(&path.display().to_string()),
        "{err}"
    );
    err
}

#[test]
fn shipped_configs_load() {
    let root = workspace_root();
    let cell = CellConfig::load(&root.join("config/cell.toml")).expect("cell.toml");
    assert_eq!(
        cell,
        CellConfig::default(),
        "cell.toml documents the defaults"
    );
    let catalog = PartCatalog::load_dir(&root.join("config/parts")).expect("parts");
    let ids: Vec<_> = catalog.parts.iter().map(|p| p.id.as_str()).collect();
    assert_eq!(ids, ["a", "b", "c", "d", "e", "f", "g", "h", "i", "j"]);
    assert!((catalog.get("h").expect("h").mass_kg() - 0.190).abs() < 1e-12);
    for name in ["sim", "cell"] {
        let t = Topology::load(&root.join(format!("config/topologies/{name}.toml"))).expect(name);
        let mut with_overrides = t.load_cell(None).expect("the topology's cell config");
        // The sim tolerates the twin's controller's scheduling (its RTDE stream and program
        // cycle, ordinary threads); the cell requires a calibration; nothing else differs (the
        // overrun flood limit included).
        assert_eq!(
            with_overrides.supervisor.max_overrun_fraction, 0.25,
            "{name}"
        );
        let r = &with_overrides.robot;
        let expected = if name == "sim" { (50, 50) } else { (3, 10) };
        assert_eq!((r.stale_periods, r.watchdog_cycles), expected, "{name}");
        // On hardware a run needs a calibration; the sim runs on the typed poses as well.
        assert_eq!(
            with_overrides.calibration.required,
            name == "cell",
            "{name}"
        );
        with_overrides.calibration.required = cell.calibration.required;
        with_overrides.robot.stale_periods = cell.robot.stale_periods;
        with_overrides.robot.watchdog_cycles = cell.robot.watchdog_cycles;
        assert_eq!(with_overrides, cell, "{name}");
        assert_eq!(
            t.instance, name,
            "each topology has its own iceoryx2 instance"
        );
    }
}

#[test]
fn missing_file_is_named() {
    let err =
        CellConfig::load(std::path::Path::new("/nonexistent/cell.toml")).expect_err("missing");
    assert!(matches!(err, ConfigError::Read { .. }));
    assert!(err.to_string().contains("/nonexistent/cell.toml"), "{err}");
}

#[test]
fn unknown_key_is_named() {
    let err = cell_error("[jig]\ndome_radius_m = 0.06\n");
    assert_eq!(err.field(), "jig.dome_radius_m", "{err}");
    assert!(err.to_string().contains("dome_radius_m"), "{err}");
    assert!(err.to_string().contains(":2"), "line number: {err}");
}

#[test]
fn wrong_type_is_named() {
    let err = cell_error("[camera]\nrate_hz = \"fast\"\n");
    assert_eq!(err.field(), "camera.rate_hz", "{err}");
}

#[test]
fn threshold_above_atmosphere_is_rejected() {
    let err = cell_error("[jig]\njam_threshold_kpa = 5.0\n");
    assert_eq!(err.field(), "jig.jam_threshold_kpa");
    assert!(err.to_string().contains("= 5"), "value: {err}");
    let err = cell_error("[jig]\njam_threshold_kpa = -120.0\n");
    assert_eq!(err.field(), "jig.jam_threshold_kpa");
    assert!(err.to_string().contains("absolute vacuum"), "{err}");
}

#[test]
fn overlapping_valve_coils_are_rejected() {
    let err = cell_error("[io]\nvacuum_valve_coil = 3\nreset_valve_coil = 3\n");
    assert_eq!(err.field(), "io.reset_valve_coil");
    assert!(err.to_string().contains("overlaps"), "{err}");
}

#[test]
fn inconsistent_values_are_rejected() {
    for (text, field) in [
        (
            "[stamp]\ndepth_min_mm = 20.0\ndepth_max_mm = 10.0\n",
            "stamp.depth_max_mm",
        ),
        ("[stamp]\ndepth_max_mm = 80.0\n", "stamp.depth_max_mm"),
        ("[jig]\nmembrane_friction = -1.0\n", "jig.membrane_friction"),
        ("[camera]\nwidth_px = 1280\n", "camera.width_px"),
        (
            "[motion]\nworkspace_max_mm = [0.0, 400.0, 600.0]\n",
            "motion.workspace_max_mm[0]",
        ),
        ("[io]\nport = 0\n", "io.port"),
        (
            "[timing]\nheartbeat_timeout_ms = 10\n",
            "timing.heartbeat_timeout_ms",
        ),
        ("[planner]\nlambda = 1.5\n", "planner.lambda"),
        ("[planner]\nspins = 0\n", "planner.spins"),
        (
            "[planner]\nantipodal_tolerance_deg = 95.0\n",
            "planner.antipodal_tolerance_deg",
        ),
        (
            "[supervisor]\nplan_lookahead = 9\n",
            "supervisor.plan_lookahead",
        ),
        (
            "[planner]\ndrop_check_trials = 50\n",
            "planner.drop_check_trials",
        ),
        (
            "[planner]\ndrop_check_depths = 0\n",
            "planner.drop_check_depths",
        ),
        (
            "[planner]\ndrop_check_min_landed = 4\n",
            "planner.drop_check_min_landed",
        ),
        (
            "[planner]\ndrop_check_alternatives = 500\n",
            "planner.drop_check_alternatives",
        ),
        (
            "[planner]\ndrop_check_sigma_deg = -1.0\n",
            "planner.drop_check_sigma_deg",
        ),
        (
            "[supervisor]\npick_from = \"table\"\npick_station_mm = [450.0, 60.0, 20.0]\n",
            "supervisor.pick_station_mm",
        ),
        (
            "[supervisor]\npick_from = \"table\"\npick_station_mm = [450.0, 390.0, 20.0]\n",
            "supervisor.pick_station_mm",
        ),
        (
            "[supervisor]\npick_from = \"belt\"\n",
            "supervisor.pick_from",
        ),
        (
            "[supervisor]\npick_search_mm = 0.0\n",
            "supervisor.pick_search_mm",
        ),
        ("[grader]\npick_yaw_steps = 0\n", "grader.pick_yaw_steps"),
        ("[supervisor]\nrefeed_ms = 0\n", "supervisor.refeed_ms"),
        (
            "[supervisor]\nrepick_min_fitness = 1.5\n",
            "supervisor.repick_min_fitness",
        ),
        (
            "[supervisor]\nmax_refeeds = 100\n",
            "supervisor.max_refeeds",
        ),
        ("[twin]\nrestitution = 1.5\n", "twin.restitution"),
        ("[twin]\nphysics_step_ms = 50.0\n", "twin.physics_step_ms"),
        ("[twin]\nsurface_noise_mm = -0.1\n", "twin.surface_noise_mm"),
        (
            "[twin]\ncamera_rotation_error_deg = [30.0, 0.0, 0.0]\n",
            "twin.camera_rotation_error_deg",
        ),
        (
            "[twin]\njig_position_error_mm = [0.0, inf, 0.0]\n",
            "twin.jig_position_error_mm[1]",
        ),
        (
            "[camera.realsense]\ndecimation = 9\n",
            "camera.realsense.decimation",
        ),
        (
            "[camera.realsense]\nhole_filling = \"all\"\n",
            "camera.realsense.hole_filling",
        ),
        (
            "[camera.realsense]\nframe_timeout_ms = 5\n",
            "camera.realsense.frame_timeout_ms",
        ),
    ] {
        let err = cell_error(text);
        assert_eq!(err.field(), field, "{text}: {err}");
    }
}

#[test]
fn negative_mass_is_rejected() {
    let err = part_error(
        "id = \"x\"\nname = \"x\"\nmass_g = -3.0\nsize_mm = [1.0, 1.0, 1.0]\nmodel = { kind = \"shaft\" }\n",
    );
    assert_eq!(err.field(), "mass_g");
    assert!(err.to_string().contains("-3"), "{err}");
}

#[test]
fn bad_length_unit_is_named() {
    let dir = TempDir::new("unit");
    dir.write("m.stl", "solid x\nendsolid x\n");
    let path = dir.write(
        "p.toml",
        "id = \"u\"\nname = \"u\"\nmass_g = 3.0\nmodel = { kind = \"mesh\", file = \"m.stl\", unit = \"furlong\" }\n",
    );
    let err = PartConfig::load(&path).expect_err("bad unit");
    assert!(err.field().starts_with("model"), "{err}");
    assert!(err.to_string().contains("furlong"), "{err}");
}

#[test]
fn missing_mesh_file_is_named() {
    let err = part_error(
        "id = \"u\"\nname = \"u\"\nmass_g = 3.0\nmodel = { kind = \"mesh\", file = \"nope.stl\", unit = \"mm\" }\n",
    );
    assert_eq!(err.field(), "model.file");
    assert!(err.to_string().contains("nope.stl"), "{err}");
}

#[test]
fn cell_overrides_are_checked_and_named() {
    let dir = TempDir::new("overrides");
    let cell = dir.write(
        "c.toml",
        &std::fs::read_to_string(workspace_root().join("config/cell.toml")).expect("cell.toml"),
    );
    let base = format!(
        "name = \"t\"\ninstance = \"t\"\ncell_config = {:?}\nparts_dir = \"p\"\n",
        cell.display().to_string()
    );
    let process = "[[process]]\nname = \"planner\"\n";
    let topology = |overrides: &str| {
        let path = dir.write("t.toml", &format!("{base}{overrides}{process}"));
        Topology::load(&path).expect("the topology itself is valid")
    };
    let t = topology("[cell_overrides.motion]\nrate_hz = 500.0\n");
    assert_eq!(t.load_cell(None).expect("valid").motion.rate_hz, 500.0);
    for (overrides, field) in [
        (
            "[cell_overrides.supervisor]\nmax_overrun_fraction = 1.5\n",
            "cell_overrides.supervisor.max_overrun_fraction",
        ),
        (
            "[cell_overrides.supervisor]\nmax_overun_fraction = 0.5\n",
            "cell_overrides.supervisor.max_overun_fraction",
        ),
        (
            "[cell_overrides.supervisor]\nmax_overrun_fraction = \"high\"\n",
            "cell_overrides.supervisor.max_overrun_fraction",
        ),
        (
            "[cell_overrides.robot_arm]\nspeed = 1\n",
            "cell_overrides.robot_arm",
        ),
        (
            "[cell_overrides]\nsupervisor = 3\n",
            "cell_overrides.supervisor",
        ),
    ] {
        let t = topology(overrides);
        let err = t.load_cell(None).expect_err(overrides);
        assert_eq!(err.field(), field, "{overrides}: {err}");
        assert!(
            err.to_string().contains(&t.file.display().to_string()),
            "names the topology: {err}"
        );
    }
}

#[test]
fn topology_errors_are_named() {
    let dir = TempDir::new("topo");
    let base = "name = \"t\"\ninstance = \"t\"\ncell_config = \"c.toml\"\nparts_dir = \"p\"\n";
    for (extra, field) in [
        ("[[process]]\nname = \"arm\"\n", "process[0].name"),
        (
            "[[process]]\nname = \"planner\"\n[[process]]\nname = \"planner\"\n",
            "process[1].name",
        ),
        (
            "[[process]]\nname = \"planner\"\nafter = [\"grader\"]\n",
            "process[0].after[0]",
        ),
        (
            "[[process]]\nname = \"planner\"\nrestart = { policy = \"on-failure\", max_restarts = 0, backoff_ms = 1 }\n",
            "process[0].restart.max_restarts",
        ),
        (
            "[[process]]\nname = \"planner\"\nrestart = { policy = \"sometimes\" }\n",
            "process[0].restart",
        ),
    ] {
        let path = dir.write("t.toml", &format!("{base}{extra}"));
        let err = Topology::load(&path).expect_err(extra);
        assert!(err.field().starts_with(field), "{extra}: {err}");
    }
    let bad = base.replace("\"t\"\ncell", "\"T-1\"\ncell") + "[[process]]\nname = \"planner\"\n";
    let path = dir.write("bad.toml", &bad);
    let err = Topology::load(&path).expect_err("instance");
    assert_eq!(err.field(), "instance", "{err}");
}

/// A topology over two hosts: each process names its host, `after` stays on a host, and a
/// topic whose ends run on different hosts must be in `[link] topics`, which may not list the
/// setpoint stream.
#[test]
fn a_topology_over_two_hosts_links_what_crosses_and_nothing_it_may_not() {
    let dir = TempDir::new("topo-hosts");
    let base = "name = \"t\"\ninstance = \"t\"\ncell_config = \"c.toml\"\nparts_dir = \"p\"\n";
    let process =
        |name: &str, host: &str| format!("[[process]]\nname = \"{name}\"\nhost = \"{host}\"\n");
    let cell: String = ["trajgen", "vacuum", "supervisor", "robot"]
        .iter()
        .map(|n| process(n, "cell-pc"))
        .collect();
    let work: String = ["planner", "grader"]
        .iter()
        .map(|n| process(n, "workstation"))
        .collect();
    let crossing = [
        "softjig/heartbeat",
        "softjig/status/request",
        "softjig/status/report",
        "softjig/plan/request",
        "softjig/plan",
        "softjig/grade/request",
        "softjig/grade/cavity",
        "softjig/grade/placement",
        "softjig/grade/sighting",
    ];
    let loopback = "cell-pc = \"tcp/127.0.0.1:7447\"\nworkstation = \"tcp/127.0.0.1:7448\"\n";
    let link_at = |topics: &[&str], endpoints: &str| {
        format!("[link]\ntopics = {topics:?}\n[link.endpoints]\n{endpoints}")
    };
    let link = |topics: &[&str]| link_at(topics, loopback);
    // Each host's end of the link.
    let links = format!(
        "{}{}",
        process("link", "cell-pc"),
        process("link", "workstation")
    );
    let load =
        |name: &str, text: String| Topology::load(&dir.write(name, &format!("{base}{text}")));
    let good = load(
        "good.toml",
        format!("{}{cell}{work}{links}", link(&crossing)),
    )
    .expect("two hosts");
    assert_eq!(good.hosts(), ["cell-pc", "workstation"]);
    let b = good.on_host("workstation").unwrap();
    let names: Vec<&str> = b.processes.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["planner", "grader", "link"]);
    let err = good.on_host("lab").unwrap_err();
    assert!(err.contains("its hosts: cell-pc, workstation"), "{err}");
    for (name, text, field, says) in [
        (
            "unlinked.toml",
            format!("{cell}{work}"),
            "link.topics",
            "softjig/heartbeat goes from planner on host \"workstation\" to supervisor on host \"cell-pc\": list it in [link] topics",
        ),
        (
            "one-missing.toml",
            format!("{}{cell}{work}{links}", link(&crossing[..8])),
            "link.topics",
            "softjig/grade/sighting goes from grader",
        ),
        (
            "setpoints.toml",
            format!(
                "{}{cell}{work}{links}",
                link(&[&crossing[..], &["softjig/robot/setpoint"]].concat())
            ),
            "link.topics[9]",
            "may not cross hosts: the 1 kHz setpoint stream",
        ),
        (
            "split-loop.toml",
            format!(
                "{}{}{}{work}{links}",
                link(
                    &[
                        &crossing[..],
                        &[
                            "softjig/motion/command",
                            "softjig/motion/status",
                            "softjig/robot/state",
                            "softjig/safety/estop"
                        ]
                    ]
                    .concat()
                ),
                process("trajgen", "workstation"),
                ["vacuum", "supervisor", "robot"]
                    .iter()
                    .map(|n| process(n, "cell-pc"))
                    .collect::<String>(),
            ),
            "link.topics",
            "softjig/robot/setpoint goes from trajgen on host \"workstation\" to robot on host \"cell-pc\", and may not cross hosts",
        ),
        (
            "no-such-topic.toml",
            format!(
                "{}{cell}{work}{links}",
                link(&[&crossing[..], &["softjig/plans"]].concat())
            ),
            "link.topics[9]",
            "is not a topic of the table",
        ),
        (
            "hostless.toml",
            format!("{}{cell}[[process]]\nname = \"planner\"\n", link(&crossing)),
            "process[4].host",
            "planner names no host while trajgen runs on \"cell-pc\"",
        ),
        (
            "after.toml",
            format!(
                "{}{cell}{}",
                link(&crossing),
                "[[process]]\nname = \"planner\"\nhost = \"workstation\"\nafter = [\"supervisor\"]\n"
            ),
            "process[4].after[0]",
            "a host's launcher waits only for its own host's processes",
        ),
        (
            "bad-host.toml",
            process("planner", "Work Station"),
            "process[0].host",
            "a-z, 0-9",
        ),
        (
            "lonely-link.toml",
            format!("{}{}", link(&crossing), process("planner", "a")),
            "link",
            "a [link] joins hosts",
        ),
        (
            "no-link-process.toml",
            format!(
                "{}{cell}{work}{}",
                link(&crossing),
                process("link", "cell-pc")
            ),
            "process",
            "host \"workstation\" runs no link process",
        ),
        (
            "two-links.toml",
            format!(
                "{}{cell}{work}{links}{}",
                link(&crossing),
                process("link", "cell-pc")
            ),
            "process[8].name",
            "appears twice in this topology (on one host)",
        ),
        (
            "link-without-link.toml",
            format!("{}{}", process("planner", "a"), process("link", "a")),
            "process[1].name",
            "a link process needs a [link]",
        ),
        (
            "no-endpoint.toml",
            format!(
                "{}{cell}{work}{links}",
                link_at(&crossing, "cell-pc = \"tcp/127.0.0.1:7447\"\n")
            ),
            "link.endpoints.workstation",
            "every host of the link needs its endpoint",
        ),
        (
            "stray-endpoint.toml",
            format!(
                "{}{cell}{work}{links}",
                link_at(
                    &crossing,
                    &format!("{loopback}lab = \"tcp/127.0.0.1:7449\"\n")
                )
            ),
            "link.endpoints.lab",
            "no process runs on host \"lab\"",
        ),
        (
            "no-port.toml",
            format!(
                "{}{cell}{work}{links}",
                link_at(&crossing, &loopback.replace(":7448", ""))
            ),
            "link.endpoints.workstation",
            "must end in :PORT",
        ),
        (
            "udp.toml",
            format!(
                "{}{cell}{work}{links}",
                link_at(
                    &crossing,
                    &loopback.replace("tcp/127.0.0.1:7448", "udp/127.0.0.1:7448")
                )
            ),
            "link.endpoints.workstation",
            "protocol \"udp\": use tcp or tls",
        ),
        (
            "plain-beyond-loopback.toml",
            format!(
                "{}{cell}{work}{links}",
                link_at(
                    &crossing,
                    &loopback.replace("127.0.0.1:7448", "10.0.0.2:7448")
                )
            ),
            "link.endpoints.workstation",
            "plain tcp beyond loopback",
        ),
        (
            "tls-without-certificates.toml",
            format!(
                "{}{cell}{work}{links}",
                link_at(
                    &crossing,
                    &loopback.replace("tcp/127.0.0.1:7448", "tls/10.0.0.2:7448")
                )
            ),
            "link.endpoints.workstation",
            "a tls endpoint needs [link.tls]",
        ),
    ] {
        let err = load(name, text).expect_err(name);
        assert_eq!(err.field(), field, "{name}: {err}");
        assert!(err.to_string().contains(says), "{name}: {err}");
    }
}

/// Run from outside the repository, a binary's default topology is not there: the error says
/// where it looked and which flag or variable names it; the variable does.
#[test]
fn a_default_topology_missing_from_elsewhere_says_how_to_name_it() {
    let dir = TempDir::new("elsewhere");
    let planner = softjig_tests::bin_dir().join("planner");
    let out = std::process::Command::new(&planner)
        .current_dir(dir.path())
        .env_remove("SOFTJIG_TOPOLOGY")
        .args(["plan", "--part", "j"])
        .output()
        .expect("run planner");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("config/topologies/sim.toml")
            && err.contains(&dir.path().display().to_string())
            && err.contains("--topology FILE or SOFTJIG_TOPOLOGY"),
        "{err}"
    );
    // The topology named by the variable: it gets past the topology (its relative cell
    // config is resolved against the topology's folder).
    let out = std::process::Command::new(&planner)
        .current_dir(dir.path())
        .env(
            "SOFTJIG_TOPOLOGY",
            workspace_root().join("config/topologies/sim.toml"),
        )
        .args(["plan", "--part", "zz"])
        .output()
        .expect("run planner");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("sim.toml"), "{err}");
}

/// The shared flags mean the same in every binary: each takes `--topology`, `--config`,
/// `--instance` and `--rerun`, also after an offline subcommand, and every offline command
/// that reads the cell config reads the one `--config` names: a bad one is bad input (exit 2),
/// named, before anything is connected to.
#[test]
fn every_binary_takes_the_shared_flags_and_its_offline_commands_honour_config() {
    let bins = [
        "planner",
        "trajgen",
        "vacuum",
        "grader",
        "supervisor",
        "robot",
        "camera",
        "simcell",
        "recorder",
    ];
    for bin in bins {
        let out = std::process::Command::new(softjig_tests::bin_dir().join(bin))
            .arg("--help")
            .output()
            .expect("run --help");
        let help = String::from_utf8_lossy(&out.stdout);
        for flag in ["--topology", "--config", "--instance", "--rerun"] {
            assert!(help.contains(flag), "{bin} --help has no {flag}:\n{help}");
        }
    }
    let dir = TempDir::new("bad-config");
    let bad = dir.write("cell.toml", "[jig]\ndome_radius_mm = -1\n");
    let topology = softjig_tests::sim_topology_file();
    let offline: [(&str, &[&str]); 6] = [
        ("planner", &["plan", "--part", "j"]),
        ("supervisor", &["--mode", "replay", "--bag", "x.mcap"]),
        (
            "trajgen",
            &[
                "plan",
                "--from",
                r#"{"position": [0, 0, 0, 0, 0, 0]}"#,
                "--to",
                r#"{"position": [0.1, 0, 0, 0, 0, 0]}"#,
            ],
        ),
        ("vacuum", &["probe"]),
        ("robot", &["probe"]),
        ("camera", &["list"]),
    ];
    // Each run from the temporary folder with the topology and the bad config after its args:
    // the exit status and stderr.
    let run = |bin: &str, args: &[&str]| {
        let out = std::process::Command::new(softjig_tests::bin_dir().join(bin))
            .current_dir(dir.path())
            .args(args)
            .arg("--topology")
            .arg(&topology)
            .arg("--config")
            .arg(&bad)
            .output()
            .expect("run");
        let err = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(out.status.code(), Some(2), "{bin} {args:?}: {err}");
        err
    };
    // The commands that read no cell config refuse one rather than ignore it.
    for (bin, args) in [
        ("planner", &["stability", "--contacts", "c.json"][..]),
        (
            "grader",
            &["sample-cavity", "--depth-mm", "20", "--out", "x.ply"][..],
        ),
        ("recorder", &["info", "x.mcap"][..]),
        ("recorder", &["rerun", "x.mcap", "x.rrd"][..]),
    ] {
        let err = run(bin, args);
        assert!(
            err.contains("reads no cell config"),
            "{bin} {args:?}: {err}"
        );
        assert!(!dir.path().join("x.ply").exists());
    }
    for (bin, args) in offline {
        let err = run(bin, args);
        assert!(
            err.contains(&bad.display().to_string()) && err.contains("dome_radius_mm"),
            "{bin} {args:?}: {err}"
        );
    }
}

/// `cargo xtask` exits as the services do: 2 for bad input or usage, named, before anything is
/// built or started; 1 for a failure while running.
#[test]
fn xtask_exits_2_on_bad_input_before_building_anything() {
    let dir = TempDir::new("xtask-exit");
    let xtask = |args: &[&str]| {
        std::process::Command::new(softjig_tests::bin_dir().join("xtask"))
            .current_dir(workspace_root())
            .args(args)
            .output()
            .expect("run xtask")
    };
    let missing = dir.path().join("no-run");
    let missing = missing.to_str().unwrap();
    let bad_config = dir.path().join("bad.toml");
    std::fs::write(&bad_config, "[planner]\nlambda = 3.0\n").unwrap();
    // A file the replay's checks refuse before they read it as a bag.
    let bag_file = bad_config.to_str().unwrap();
    let bad_topology = dir.path().join("topology.toml");
    let sim = std::fs::read_to_string(workspace_root().join("config/topologies/sim.toml")).unwrap();
    std::fs::write(
        &bad_topology,
        sim.replace("../cell.toml", bad_config.to_str().unwrap())
            .replace(
                "\"../parts\"",
                &format!("{:?}", workspace_root().join("config/parts")),
            ),
    )
    .unwrap();
    for (args, says) in [
        (vec!["sim", "--no-build", "--parts", "zz"], "no part \"zz\""),
        (vec!["sim", "--no-build", "--cycles", "0"], "--cycles 0"),
        (
            vec!["sim", "--no-build", "--pick-from", "belt"],
            "\"belt\": fixture or table",
        ),
        (
            vec![
                "sim",
                "--no-build",
                "--topology",
                bad_topology.to_str().unwrap(),
            ],
            "planner.lambda",
        ),
        (
            vec![
                "sim",
                "--no-build",
                "--config",
                bad_config.to_str().unwrap(),
            ],
            "planner.lambda",
        ),
        (vec!["report", missing], "no-run"),
        (
            vec!["config", "--config", bad_config.to_str().unwrap()],
            "planner.lambda",
        ),
        (vec!["sim", "--no-such-flag"], "--no-such-flag"),
        (
            vec!["cell", "--no-build", "--host", "lab"],
            "names no hosts: every process runs on this one",
        ),
        (
            vec!["replay", bag_file, "--only", "camera"],
            "\"camera\" cannot be replayed",
        ),
        (
            vec!["replay", bag_file, "--only", "supervisor", "--speed", "2"],
            "--speed and --bag-out are for the live grader and planner",
        ),
    ] {
        let out = xtask(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "xtask {args:?}: {err}");
        assert!(err.contains(says), "xtask {args:?}: {err}");
        assert!(!err.contains("==> building"), "xtask {args:?} built: {err}");
    }
}

/// `cargo xtask config` prints the cell config a topology's processes run with: the
/// topology's cell config with its overrides, which reads back as the same config.
#[test]
fn xtask_config_prints_the_merged_config_that_reads_back() {
    let out = std::process::Command::new(softjig_tests::bin_dir().join("xtask"))
        .current_dir(workspace_root())
        .arg("config")
        .output()
        .expect("run xtask config");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let printed: CellConfig =
        softjig_shared::config::parse_toml(std::path::Path::new("(stdout)"), &text).unwrap();
    let topology = Topology::load(&workspace_root().join("config/topologies/sim.toml")).unwrap();
    let merged = topology.load_cell(None).unwrap();
    assert_eq!(printed, merged);
    // The sim's override, not cell.toml's value.
    assert_eq!(printed.robot.watchdog_cycles, 50);
}

/// With `--json`, a failing offline command says so on stdout too: one JSON object with the
/// error and the exit status, beside `error: …` on stderr, in every tool that has `--json`.
#[test]
fn with_json_every_failure_is_a_json_object_on_stdout() {
    let dir = TempDir::new("json-errors");
    let missing = dir.path().join("missing.ply");
    let missing = missing.to_str().unwrap();
    let closed = softjig_tests::free_port().to_string();
    let cases: Vec<(&str, Vec<&str>, u8)> = vec![
        ("planner", vec!["plan", "--part", "zz", "--json"], 2),
        (
            "planner",
            vec!["stability", "--contacts", missing, "--json"],
            2,
        ),
        (
            "trajgen",
            vec!["plan", "--from", "{", "--to", "{}", "--json"],
            2,
        ),
        (
            "grader",
            vec![
                "register", "--source", missing, "--target", missing, "--json",
            ],
            2,
        ),
        (
            "vacuum",
            vec!["probe", "--host", "127.0.0.1", "--port", &closed, "--json"],
            1,
        ),
        ("xtask", vec!["report", missing, "--json"], 2),
    ];
    for (bin, args, code) in cases {
        let out = std::process::Command::new(softjig_tests::bin_dir().join(bin))
            .current_dir(workspace_root())
            .args(&args)
            .output()
            .expect("run");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(
            out.status.code(),
            Some(i32::from(code)),
            "{bin} {args:?}: {err}"
        );
        assert!(err.starts_with("error: "), "{bin} {args:?}: {err}");
        let doc: serde_json::Value = serde_json::from_slice(&out.stdout)
            .unwrap_or_else(|e| panic!("{bin} {args:?}: stdout is not JSON ({e}): {out:?}"));
        assert_eq!(doc["exit_code"], code, "{bin} {args:?}");
        let msg = doc["error"].as_str().unwrap();
        assert!(err.contains(msg), "{bin} {args:?}: {msg:?} vs {err:?}");
    }
}
