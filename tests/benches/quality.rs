//! How close the controller drives to the best the ground allows:
//! `cargo bench -p vibrobot-tests --bench quality` prints the matrix of
//! `vibrobot_tests::quality` for the sensors' default noise seed (deterministic: the
//! same numbers every run), then how each cell moves over other draws of the noise:
//! `QUALITY_SEEDS` (default `0,1,2,3`; empty for none).
#![allow(clippy::expect_used)] // a bad QUALITY_SEEDS is the caller's to fix

use vibrobot_tests::quality::{load_table, matrix, matrix_for_seed, table, Cell, BACKSLIP_LIMIT};

fn main() {
    let cells = matrix();
    print!("{}", table(&cells));
    print!("\nload steps:\n\n{}", load_table(&cells));
    let worst = cells
        .iter()
        .filter_map(Cell::share)
        .fold(f64::INFINITY, f64::min);
    println!(
        "\nworst share of the optimum: {:.1} % (target ≥ 95 %)",
        100.0 * worst
    );
    for cell in cells.iter().filter(|c| c.share().is_some_and(|s| s < 0.95)) {
        println!(
            "  {:?} on {} towing {:.0} %: {:.2} %",
            cell.configuration,
            cell.surface,
            100.0 * cell.load_share,
            100.0 * cell.share().unwrap_or(0.0)
        );
    }
    let seeds: Vec<u64> = std::env::var("QUALITY_SEEDS")
        .unwrap_or_else(|_| "0,1,2,3".into())
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| {
            s.trim()
                .parse()
                .expect("QUALITY_SEEDS: comma-separated integers")
        })
        .collect();
    if seeds.is_empty() {
        return;
    }
    let draws: Vec<Vec<Cell>> = seeds.iter().map(|&seed| matrix_for_seed(seed)).collect();
    println!("\nover noise seeds {seeds:?}:");
    for (seed, cells) in seeds.iter().zip(&draws) {
        let loaded = cells
            .iter()
            .filter(|c| c.load_share > 0.0)
            .filter_map(Cell::share);
        let short_after = cells.iter().filter(|c| c.short_after_the_step()).count();
        let over_limit = cells.iter().filter(|c| c.backslip > BACKSLIP_LIMIT).count();
        let short_load = cells.iter().filter(|c| c.load_step.short()).count();
        let worst_load = cells
            .iter()
            .filter_map(|c| c.load_step.share())
            .fold(f64::INFINITY, f64::min);
        let over_after_load = cells
            .iter()
            .filter(|c| c.load_step.backslip > BACKSLIP_LIMIT)
            .count();
        println!(
            "  seed {seed}: under load ≥ {:.1} %; {short_after} cell(s) under 90 % after the step; {over_limit} cell(s) over the back-slip limit; load steps ≥ {:.1} %, {short_load} under 90 %, {over_after_load} over the limit in their 3rd second",
            100.0 * loaded.fold(f64::INFINITY, f64::min),
            100.0 * worst_load,
        );
    }
    println!("\n| config | surface | load | share | back-slip | after the step | after the load step |\n|---|---|---|---|---|---|---|");
    let range = |values: Vec<f64>| {
        let (lo, hi) = values
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                (lo.min(*v), hi.max(*v))
            });
        format!("{:.1}–{:.1} %", 100.0 * lo, 100.0 * hi)
    };
    for (i, cell) in draws[0].iter().enumerate() {
        let of = |f: &dyn Fn(&Cell) -> Option<f64>| {
            range(draws.iter().filter_map(|d| f(&d[i])).collect())
        };
        println!(
            "| {:?} | {} | {:.0} % | {} | {} | {} {} | → {:.0} % {} |",
            cell.configuration,
            cell.surface,
            100.0 * cell.load_share,
            of(&Cell::share),
            of(&|c| Some(c.backslip)),
            cell.step,
            of(&Cell::after_share),
            100.0 * cell.load_step.to_share,
            of(&|c| c.load_step.share()),
        );
    }
}
