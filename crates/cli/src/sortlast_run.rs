//! Sort-last frames on the command line (`--distribution sort-last`, `--composite`, `--rle`):
//! the baseline the paper compares sort-first against (§6.4).

use sortfirst_comm::NetworkChoice;
use sortfirst_sortlast::SortLastReport;

/// Prints the per-unit table of a sort-last frame.
pub fn print_sort_last_table(r: &SortLastReport, network: &NetworkChoice) {
    println!(
        "{:>4} {:>22} {:>8} {:>10} {:>9} {:>9} {:>11} {:>9}",
        "unit", "bbox (x,y,w,h)", "bricks", "render ms", "comp ms", "msgs", "comp bytes", "gather B"
    );
    for u in &r.units {
        println!(
            "{:>4} {:>22} {:>8} {:>10.1} {:>9.2} {:>9} {:>11} {:>9}",
            u.rank,
            format!("{},{},{},{}", u.bbox[0], u.bbox[1], u.bbox[2], u.bbox[3]),
            u.bricks_held,
            u.render_ms,
            u.composite_ms,
            u.composite_messages_sent,
            u.composite_bytes_sent,
            u.gather_bytes
        );
    }
    for u in &r.units {
        if let Some(c) = &u.cache {
            println!("{:>4} {}", u.rank, crate::cluster_run::cache_line(c));
        }
    }
    let (slow, fast) = r.render_spread();
    println!(
        "sort-last ({}{}): {:.1} ms measured at the display unit; render slowest {slow:.1} ms, fastest {fast:.1} ms",
        r.method,
        if r.rle { ", RLE" } else { "" },
        r.wall_ms
    );
    crate::cluster_run::print_modelled(&r.stages(), network);
}
