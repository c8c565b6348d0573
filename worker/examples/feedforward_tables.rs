//! Regenerates the feed-forward tables of the baseline ECU (`EcuParams::vtg`, `EcuParams::egr`
//! in `mvem/params.rs`) with [`Ecu::feedforward_tables`]: at every (speed, load) point of a
//! table's grid the steady PI outputs of the ECU ([`Ecu::steady_positions`]). Prints the Rust
//! literals of both tables of both built-in engines, and the largest difference from the tables
//! in the code (a test, `feedforward_tables_are_the_steady_pi_outputs`, keeps it below 0.002).
//!
//! ```sh
//! cargo run -p calib-worker --example feedforward_tables
//! ```

use calib_worker::mvem::EngineParams;
use calib_worker::mvem::ecu::Ecu;
use calib_worker::mvem::maps::Map2;

fn print_table(label: &str, table: &Map2) {
    println!("    {label}: values: vec![");
    for row in &table.values {
        let cells: Vec<String> = row.iter().map(|v| format!("{v:?}")).collect();
        println!("        vec![{}],", cells.join(", "));
    }
    println!("    ],");
}

fn main() {
    for name in EngineParams::BUILTIN {
        let p = EngineParams::builtin(name).expect("a built-in engine");
        let (vtg, egr) = Ecu::feedforward_tables(&p);
        println!("{name}:");
        print_table("vtg", &vtg);
        print_table("egr", &egr);
        println!(
            "  largest difference from the code's tables: vtg {:.3}, egr {:.3}",
            vtg.max_difference(&p.ecu.vtg),
            egr.max_difference(&p.ecu.egr)
        );
    }
}
