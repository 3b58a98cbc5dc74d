//! What verifying every CRC costs when reading a bag: `cargo bench -p metriscope_bag
//! --bench read` reads the shipped folds bag ten times with `BagReader` (every check on)
//! and with mcap's own streaming reader without checks (the same payload copies), and
//! prints a table.

use std::io::BufReader;
use std::path::Path;
use std::time::Instant;

use metriscope_bag::BagReader;

fn main() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../bags/sim_folds_s22.mcap");
    let mb = std::fs::metadata(&path).expect("shipped bag").len() as f64 / 1e6;
    let runs = 10;
    let time = |read: &dyn Fn() -> usize| {
        read(); // warm the page cache
        let t = Instant::now();
        let n: usize = (0..runs).map(|_| read()).sum();
        (
            t.elapsed().as_secs_f64() / f64::from(runs) * 1e3,
            n / runs as usize,
        )
    };
    let checked = time(&|| {
        BagReader::open(&path)
            .expect("open")
            .map(|m| m.expect("message").data.len().min(1))
            .sum()
    });
    let unchecked = time(&|| {
        let f = std::fs::File::open(&path).expect("open");
        mcap::io::MessageReader::new(BufReader::with_capacity(1 << 16, f))
            .map(|m| m.expect("message").data.into_owned().len().min(1))
            .sum()
    });
    println!("| reader | bag MB | messages | ms per read | MB/s |");
    println!("|---|---|---|---|---|");
    for (name, (ms, n)) in [
        ("BagReader (every CRC, bounded lengths)", checked),
        ("mcap MessageReader, no checks", unchecked),
    ] {
        println!(
            "| {name} | {mb:.1} | {n} | {ms:.1} | {:.0} |",
            mb / ms * 1e3
        );
    }
    println!(
        "cost of the checks: {:+.0} %",
        (checked.0 / unchecked.0 - 1.0) * 100.0
    );
}
