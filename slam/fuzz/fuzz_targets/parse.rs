//! Feeds arbitrary bytes to the g2o and TORO readers, and checks that whatever they accept
//! passes `PoseGraph::validate`, writes, and reads back (a second trip exactly, bit for bit).
//!
//! Run from `slam/fuzz` with a nightly toolchain (`cargo install cargo-fuzz` once):
//!
//!     cargo +nightly fuzz run parse -- -max_total_time=120
//!
//! Seed inputs help it find the record tags sooner, e.g.
//! `mkdir -p corpus/parse && head -c 4000 ../../../shared/datasets/M3500.g2o > corpus/parse/m3500`.

#![no_main]

use libfuzzer_sys::fuzz_target;
use sextant_slam::graph::PoseGraph;
use sextant_slam::io::{Format, ReadOptions, parse_graph, parse_graph_bytes, write_graph_to};

fn write(graph: &PoseGraph, format: Format) -> Result<String, String> {
    let mut out = Vec::new();
    write_graph_to(graph, &mut out, "fuzz-out", format).map_err(|e| e.to_string())?;
    String::from_utf8(out).map_err(|e| e.to_string())
}

fn reread(text: &str, format: Format) -> PoseGraph {
    match parse_graph(text, "fuzz-out", format, &ReadOptions::default()) {
        Ok(loaded) => loaded.graph,
        Err(e) => panic!("our own output does not read back: {e}\n{text}"),
    }
}

fuzz_target!(|data: &[u8]| {
    let lossy = String::from_utf8_lossy(data);
    for format in [Format::G2o, Format::Toro] {
        for fix_information in [false, true] {
            let opts = ReadOptions { fix_information };
            let _ = parse_graph_bytes(data, "fuzz", format, &opts);
            let Ok(loaded) = parse_graph(&lossy, "fuzz", format, &opts) else {
                continue;
            };
            let g = &loaded.graph;
            let _ = (
                g.is_3d(),
                g.pose_ids(),
                g.landmark_ids(),
                g.odometry().count(),
                g.loop_closures().count(),
            );
            if let Err(e) = g.validate() {
                panic!("the reader accepted a graph that validate rejects: {e}");
            }
            let text = match write(g, format) {
                Ok(text) => text,
                Err(e) => {
                    let landmarks = !g.landmark_ids().is_empty();
                    assert!(format == Format::Toro && landmarks, "cannot write: {e}");
                    continue;
                }
            };
            let once = reread(&text, format);
            if format == Format::Toro && g.is_3d() {
                // Euler angles round-trip only to rounding.
                continue;
            }
            let again = match write(&once, format) {
                Ok(text) => reread(&text, format),
                Err(e) => panic!("cannot write what was read back: {e}"),
            };
            assert!(again == once, "the second round trip is not exact");
        }
    }
});
