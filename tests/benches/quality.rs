//! How close the controller drives to the best the ground allows:
//! `cargo bench -p vibrobot-tests --bench quality` prints the matrix of
//! `vibrobot_tests::quality` (deterministic: the same numbers every run).

fn main() {
    let cells = vibrobot_tests::quality::matrix();
    print!("{}", vibrobot_tests::quality::table(&cells));
    let worst = cells
        .iter()
        .filter_map(vibrobot_tests::quality::Cell::share)
        .fold(f64::INFINITY, f64::min);
    println!(
        "\nworst share of the optimum: {:.0} % (target ≥ 95 %)",
        100.0 * worst
    );
}
