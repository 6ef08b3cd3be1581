//! The paper's Table 1, reproduced with one parameter set per surface and configuration.
#![allow(clippy::unwrap_used)]

use robot_model::{surface, RobotFile};
use sim_backend::analysis::{tow, MeasureOptions};
use sim_backend::table1::{self, Configuration, MEASUREMENTS};

#[test]
fn every_row_within_ten_percent_and_rms_within_seven() {
    let rows = table1::compare().unwrap();
    assert_eq!(rows.len(), MEASUREMENTS.len());
    for row in &rows {
        assert!(
            row.error_ratio.abs() <= 0.10,
            "{} {:?} at {} Hz: measured {} N, simulated {:.2} N",
            row.surface,
            row.configuration,
            row.freq_hz,
            row.measured_n,
            row.simulated_n
        );
    }
    let rms = table1::rms_error(&rows);
    assert!(rms <= 0.07, "RMS error {:.1}%", 100.0 * rms);
}

#[test]
fn parameters_are_physically_plausible_and_shared() {
    for name in surface::SURFACE_NAMES {
        let s = surface::preset(name).unwrap();
        s.validate().unwrap();
        assert!(s.mu_static < 0.9, "{name}: μs {}", s.mu_static);
        assert!(s.mu_kinetic < s.mu_static && s.mu_rolling < s.mu_kinetic);
    }
    let (a, b) = (Configuration::A.robot(), Configuration::B.robot());
    // One spring set; B differs by the masses the paper gives.
    assert_eq!(a.spring_stiffness_n_m, b.spring_stiffness_n_m);
    assert_eq!(a.damping_ratio, b.damping_ratio);
    assert!((a.total_mass_kg() - 2.5).abs() < 1e-12 && a.oscillating_mass_kg == 1.0);
    assert!((b.total_mass_kg() - 3.12).abs() < 1e-12 && b.oscillating_mass_kg == 1.6);
}

#[test]
fn the_shipped_robot_files_are_the_table_configurations() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
    let a = RobotFile::load(&dir.join("table1-a.toml")).unwrap();
    let b = RobotFile::load(&dir.join("table1-b.toml")).unwrap();
    assert_eq!(a.robot, Configuration::A.robot());
    assert_eq!(b.robot, Configuration::B.robot());
    assert_eq!(b.surface(Some("tarmac")).unwrap(), surface::TARMAC);
}

#[test]
fn towing_force_settles_instead_of_creeping() {
    // Exact stick: once the dynamometer balances the drive, longer runs give the same pull.
    let row = &MEASUREMENTS[1];
    let setup = table1::setup(row);
    let short = tow(&setup, row.freq_hz, &MeasureOptions::default()).unwrap();
    let long = tow(
        &setup,
        row.freq_hz,
        &MeasureOptions {
            settle_s: Some(40.0),
            max_tow_s: 90.0,
            ..MeasureOptions::default()
        },
    )
    .unwrap();
    let change = (short.towing_force_n - long.towing_force_n).abs() / long.towing_force_n;
    assert!(
        change < 0.005,
        "{} N vs {} N",
        short.towing_force_n,
        long.towing_force_n
    );
}

#[test]
fn towing_force_grows_with_grip() {
    let row = &MEASUREMENTS[4];
    let mut setup = table1::setup(row);
    let on = |setup: &sim_backend::SimConfig| {
        tow(setup, row.freq_hz, &MeasureOptions::default())
            .unwrap()
            .towing_force_n
    };
    let tarmac = on(&setup);
    setup.surface = surface::CEMENT;
    let cement = on(&setup);
    setup.surface = surface::PV;
    let pv = on(&setup);
    assert!(pv < tarmac && tarmac < cement, "{pv} {tarmac} {cement}");
}
