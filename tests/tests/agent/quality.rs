//! The quality matrix (`vibrobot_tests::quality`): the controller against the offline
//! optimum on surfaces × loads × robots, on the virtual clock, with the sensors' default
//! noise seed (the `quality` bench shows how the cells move on others). It holds the
//! controller to what it reaches (docs/controller.md has the table): ≥ 97 % running free,
//! ≥ 95 % under any load, as the issue asks (94.67 and 94.63 % in two cells until the slip
//! monitor took its bins per sample, 2026-12-20), within the back-slip limit; after a step
//! ≥ 90 % in all but one cell, an ill-conditioned optimum (≥ 55 %) the doc explains. It
//! fails if the controller gets worse (with the encoder's
//! back-slip measure of before, A towing 80 % on PV reaches 92 %; with steps that do not
//! grow, B towing 80 % on cement is at 89 % after 0.6 kg is added). After a step of the
//! load, ≥ 90 % in every cell (before the back-slip guard fell faster under a lasting
//! slip and lifted its ceiling well past the last boundary, eight cells were under 90 %,
//! a dropped load at 28 %; before it saw a dropped load in the speed, A dropping 80 % on
//! PV was at 85 %).

use vibrobot_tests::quality::{
    load_table, matrix, matrix_for_seed, table, Cell, AFTER_STEP_TARGET, BACKSLIP_LIMIT,
};

/// The default seed's matrix, computed once for the tests that read it.
fn default_matrix() -> &'static [Cell] {
    static CELLS: std::sync::OnceLock<Vec<Cell>> = std::sync::OnceLock::new();
    CELLS.get_or_init(matrix)
}

/// A cell and its step, for a failure's message.
fn stepped(c: &Cell) -> String {
    format!(
        "{:?} on {} towing {:.2} N, {}",
        c.configuration, c.surface, c.load_n, c.step
    )
}

#[test]
fn the_controller_drives_near_the_offline_optimum_on_every_ground_and_load() {
    let cells = default_matrix();
    eprintln!("{}", table(cells));
    assert_eq!(cells.len(), 18);
    for cell in cells {
        let what = format!(
            "{:?} on {} towing {:.2} N",
            cell.configuration, cell.surface, cell.load_n
        );
        let share = cell.share().unwrap_or_else(|| panic!("{what}: no optimum"));
        let floor = if cell.load_share == 0.0 { 0.97 } else { 0.95 };
        assert!(
            share >= floor,
            "{what}: {:.0} % of the optimum",
            100.0 * share
        );
        assert!(
            cell.backslip <= BACKSLIP_LIMIT,
            "{what}: back-slip {:.1} %",
            100.0 * cell.backslip
        );
        let after = cell.after_share().unwrap_or(1.0);
        let after_floor = if cell.load_share == 0.0 { 0.95 } else { 0.55 };
        assert!(
            after >= after_floor,
            "{what}, {}: {:.0} % of the new optimum",
            cell.step,
            100.0 * after
        );
    }
    // Past the one ill-conditioned optimum, every loaded cell is back at 90 % (B
    // towing 80 % on cement with 0.6 kg added was at 85 % while the seeker compared
    // windows the phase loop was still moving the drive in, 89 % while its steps did
    // not grow; A towing 80 % from PV onto tarmac at 89 % while the first slip after a
    // lifted ceiling held it down a full second).
    let mut loaded_after: Vec<(f64, String)> = cells
        .iter()
        .filter(|c| c.load_share > 0.0)
        .map(|c| (c.after_share().unwrap_or(1.0), stepped(c)))
        .collect();
    loaded_after.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (after, what) in loaded_after.iter().skip(1) {
        assert!(
            *after >= AFTER_STEP_TARGET,
            "{what}: {:.1} % of the new optimum",
            100.0 * after
        );
    }
    let short_after_a_step: Vec<String> = cells
        .iter()
        .filter(|c| c.short_after_the_step())
        .map(stepped)
        .collect();
    assert!(
        short_after_a_step.len() <= 1,
        "under 90 % of the new optimum 3 s after a step: {short_after_a_step:?}"
    );
}

#[test]
fn after_a_step_of_the_load_the_controller_is_back_near_the_new_optimum() {
    let cells = default_matrix();
    eprintln!("{}", load_table(cells));
    let short: Vec<String> = cells
        .iter()
        .filter(|cell| cell.load_step.short() || cell.load_step.share().is_none())
        .map(|cell| {
            let step = &cell.load_step;
            format!(
                "{:?} on {}, towing {:.2} → {:.2} N: {}",
                cell.configuration,
                cell.surface,
                cell.load_n,
                step.to_n,
                step.share()
                    .map_or("no optimum".to_owned(), |s| format!("{:.1} %", 100.0 * s))
            )
        })
        .collect();
    assert!(
        short.is_empty(),
        "under 90 % of the new optimum 3 s after a load step: {short:?}"
    );
    // A load picked up can leave the robot a little past the back-slip limit in that
    // second (the ceiling still settling onto the new boundary: up to 2.6 % on this
    // seed), never far past it (with the ceiling falling at 0.8 Hz/s only, 4–22 %, and
    // the speed over the new optimum by as much as 209 %).
    let slipping: Vec<String> = cells
        .iter()
        .filter(|cell| cell.load_step.backslip > 1.5 * BACKSLIP_LIMIT)
        .map(|cell| {
            format!(
                "{:?} on {}, {:.2} → {:.2} N: {:.1} %",
                cell.configuration,
                cell.surface,
                cell.load_n,
                cell.load_step.to_n,
                100.0 * cell.load_step.backslip
            )
        })
        .collect();
    assert!(
        slipping.is_empty(),
        "over 1.5 times the back-slip limit 3 s after a load step: {slipping:?}"
    );
}

/// Running free, the controller meets the targets whatever the noise draws
/// (loaded cells move by a few points with the seed and are held above on seed 0
/// only; docs/controller.md has the ranges).
#[test]
fn running_free_it_meets_the_targets_on_other_noise_seeds_too() {
    for seed in 1..=3 {
        for cell in matrix_for_seed(seed).iter().filter(|c| c.load_share == 0.0) {
            let what = format!("seed {seed}: {:?} on {}", cell.configuration, cell.surface);
            let share = cell.share().unwrap_or_else(|| panic!("{what}: no optimum"));
            assert!(
                share >= 0.97,
                "{what}: {:.1} % of the optimum",
                100.0 * share
            );
            let after = cell.after_share().unwrap_or(1.0);
            assert!(
                after >= AFTER_STEP_TARGET,
                "{what}, {}: {:.1} % of the new optimum",
                cell.step,
                100.0 * after
            );
        }
    }
}
