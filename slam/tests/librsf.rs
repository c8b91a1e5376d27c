#![allow(clippy::unwrap_used, clippy::expect_used)]
//! The libRSF reader: every record type from inline text, every error naming its line and
//! field, and the published inputs' record counts (when `../shared/datasets` or
//! `$SEXTANT_DATASETS` is there).

mod common;

use std::path::Path;

use sextant_slam::datasets::librsf::{
    Angle, LibRsfData, LoopCandidate, Odometry2, Point2, Range2, parse_librsf, read_librsf,
};
use sextant_slam::io::FileErrorKind;

fn parse(text: &str) -> Result<LibRsfData, sextant_slam::io::FileError> {
    parse_librsf(text, Path::new("inline.txt"))
}

#[test]
fn every_record_type_parses() {
    let text = "\
odom2 1 -1.03039 -0.01135 -0.013225 0.000515 0.0010065 0.000517   \n\
\n\
range2 0 76.056 0.25 -24.57 -72.91 1 0   \n\
range2 0.5 70.5 0.36 -57.9 -39.5 2\n\
loop 21.270827531815 19.271327495575 0.66666666666667\r\n\
point2 0.2 -4.83 0.36 0 0 0 0\n\
angle 0.2 -3.1214962097449 0\n";
    let d = parse(text).unwrap();
    assert_eq!(d.len(), 6);
    assert_eq!(
        d.odometry,
        vec![Odometry2 {
            line: 1,
            time: 1.0,
            vx: -1.03039,
            vy: -0.01135,
            turn_rate: -0.013225,
            variance: [0.000515, 0.0010065, 0.000517],
        }]
    );
    assert_eq!(
        d.ranges[0],
        Range2 {
            line: 3,
            time: 0.0,
            range: 76.056,
            variance: 0.25,
            module: nalgebra::Vector2::new(-24.57, -72.91),
            module_id: 1,
            column8: Some(0.0),
        }
    );
    assert_eq!(d.ranges[1].module_id, 2);
    assert_eq!(d.ranges[1].column8, None);
    assert_eq!(d.ranges[1].line, 4);
    assert_eq!(
        d.loops,
        vec![LoopCandidate {
            line: 5,
            time: 21.270827531815,
            time_ref: 19.271327495575,
            similarity: 0.66666666666667,
        }]
    );
    assert_eq!(
        d.points,
        vec![Point2 {
            line: 6,
            time: 0.2,
            position: nalgebra::Vector2::new(-4.83, 0.36),
            covariance: [0.0; 4],
        }]
    );
    assert_eq!(
        d.angles,
        vec![Angle {
            line: 7,
            values: [0.2, -3.1214962097449, 0.0],
        }]
    );
}

/// Parses `text`, expects an error on `line` at `field`, and returns its kind.
fn error_at(text: &str, line: usize, field: &str) -> FileErrorKind {
    let e = parse(text).expect_err(text);
    assert_eq!(e.path, "inline.txt", "{e}");
    assert_eq!(e.line, line, "{e}");
    assert_eq!(e.field.as_deref(), Some(field), "{e}");
    let shown = e.to_string();
    assert!(
        shown.starts_with(&format!("inline.txt:{line}: field `{field}`")),
        "{shown}"
    );
    e.kind
}

const GOOD: &str = "odom2 1 1 0 0 0.1 0.1 0.1\n";

#[test]
fn unknown_type_names_line_and_type() {
    let kind = error_at(&format!("{GOOD}\nodom3 1 2 3\n"), 3, "type");
    match kind {
        FileErrorKind::Invalid { message } => assert!(message.contains("`odom3`"), "{message}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn too_few_fields_name_the_first_missing_one() {
    let cases = [
        ("odom2 1 1 0 0 0.1 0.1", "var_turn_rate", 6, 7),
        ("range2 0 76 0.25 -24 -72", "module_id", 5, 6),
        ("loop 21 19", "similarity", 2, 3),
        ("point2 0 1 2 0 0", "cov_yx", 5, 7),
        ("angle 0", "value[1]", 1, 3),
    ];
    for (line, field, found_want, expected_want) in cases {
        match error_at(&format!("{GOOD}{line}\n"), 2, field) {
            FileErrorKind::MissingField {
                found, expected, ..
            } => {
                assert_eq!((found, expected), (found_want, expected_want), "{line}");
            }
            other => panic!("{line}: {other:?}"),
        }
    }
}

#[test]
fn too_many_fields_name_the_first_extra_column() {
    let cases = [
        ("odom2 1 1 0 0 0.1 0.1 0.1 9", "column 9"),
        ("range2 0 76 0.25 -24 -72 1 0 5", "column 9"),
        ("loop 21 19 0.5 1", "column 5"),
        ("point2 0 1 2 0 0 0 0 0", "column 9"),
        ("angle 0 1 2 3", "column 5"),
    ];
    each_fails(&cases, |kind| matches!(kind, FileErrorKind::Invalid { .. }));
}

/// Each line, after a good one, fails on line 2 in the field given with it, with an error
/// that `expected` accepts.
fn each_fails(cases: &[(&str, &str)], expected: fn(&FileErrorKind) -> bool) {
    for &(line, field) in cases {
        let kind = error_at(&format!("{GOOD}{line}\n"), 2, field);
        assert!(expected(&kind), "{line}: {kind:?}");
    }
}

#[test]
fn bad_numbers_name_their_field() {
    let not_numbers = [
        ("odom2 1 1 zero 0 0.1 0.1 0.1", "vy", "zero"),
        ("range2 0 76 0.25 -24 -72 one 0", "module_id", "one"),
        ("range2 0 76 0.25 -24 -72 1 x", "column8", "x"),
        ("loop 21 1,9 0.5", "time_ref", "1,9"),
        ("point2 0 1 2 0 0 0 --0", "cov_yy", "--0"),
        ("angle 0 pi 0", "value[1]", "pi"),
    ];
    for (line, field, want) in not_numbers {
        match error_at(&format!("{GOOD}{line}\n"), 2, field) {
            FileErrorKind::NotANumber { text } => assert_eq!(text, want),
            other => panic!("{line}: {other:?}"),
        }
    }
    let not_finite = [
        ("odom2 nan 1 0 0 0.1 0.1 0.1", "time"),
        ("range2 0 inf 0.25 -24 -72 1 0", "range"),
        ("loop 21 19 NaN", "similarity"),
        ("point2 0 1 -infinity 0 0 0 0", "y"),
        ("angle 0 0 inf", "value[2]"),
    ];
    each_fails(&not_finite, |kind| {
        matches!(kind, FileErrorKind::NotFinite { .. })
    });
}

#[test]
fn out_of_range_values_name_their_field() {
    let cases = [
        ("odom2 1 1 0 0 0.1 -0.1 0.1", "var_vy", "-0.1"),
        ("range2 0 76 -0.25 -24 -72 1 0", "var_range", "-0.25"),
        ("range2 0 76 0.25 -24 -72 1.5 0", "module_id", "1.5"),
        ("range2 0 76 0.25 -24 -72 -1 0", "module_id", "-1"),
        ("loop 21 19 1.5", "similarity", "1.5"),
        ("loop 21 19 -0.1", "similarity", "-0.1"),
        ("point2 0 1 2 -1 0 0 0", "cov_xx", "-1"),
        ("point2 0 1 2 0 0 0 -1", "cov_yy", "-1"),
    ];
    for (line, field, want) in cases {
        match error_at(&format!("{GOOD}{line}\n"), 2, field) {
            FileErrorKind::OutOfRange { text, .. } => assert_eq!(text, want, "{line}"),
            other => panic!("{line}: {other:?}"),
        }
    }
    // Off-diagonal covariance entries and zero variances are allowed.
    assert!(parse("point2 0 1 2 0 -3 -3 0\nodom2 0 0 0 0 0 0 0\n").is_ok());
}

#[test]
fn empty_and_binary_files_are_errors() {
    let e = parse("\n   \n# nothing\n").unwrap_err();
    assert!(matches!(e.kind, FileErrorKind::Empty), "{e}");
    let e = parse("odom2 1 1 0 0 0.1 0.1 0.1\nodom2 2\0").unwrap_err();
    assert!(matches!(e.kind, FileErrorKind::Binary { .. }), "{e}");
    assert_eq!(e.line, 2);

    let dir = std::env::temp_dir().join(format!("sextant-librsf-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.txt");
    std::fs::write(&bad, b"odom2 1 1 0 0 0.1 0.1 0.1\n\xff\xfe\n").unwrap();
    let e = read_librsf(&bad).unwrap_err();
    assert!(matches!(e.kind, FileErrorKind::Binary { .. }), "{e}");
    assert_eq!((e.path.as_str(), e.line), (bad.to_str().unwrap(), 2));
    let e = read_librsf(&dir.join("missing.txt")).unwrap_err();
    assert!(matches!(e.kind, FileErrorKind::Io { .. }), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The record counts of `../shared/datasets/README.md`, section 5.
#[test]
fn published_inputs_have_the_documented_counts() {
    let Some(dir) = common::datasets() else {
        return;
    };
    let dir = dir.join("librsf");
    if !dir.is_dir() {
        eprintln!("skipped: no librsf datasets at {}", dir.display());
        return;
    }
    for noise in ["heavy-tailed", "multimodal", "skewed"] {
        let d =
            read_librsf(&dir.join(format!("Ranging_Simulation/M3500_{noise}_Input.txt"))).unwrap();
        assert_eq!((d.odometry.len(), d.ranges.len()), (3499, 28000), "{noise}");
        assert!(d.loops.is_empty() && d.points.is_empty() && d.angles.is_empty());
        let modules: std::collections::BTreeSet<u64> =
            d.ranges.iter().map(|r| r.module_id).collect();
        assert_eq!(modules.len(), 8, "{noise}");
    }
    let gt = read_librsf(&dir.join("Ranging_Simulation/M3500_GT.txt")).unwrap();
    assert_eq!((gt.points.len(), gt.angles.len()), (3500, 3500));

    let corridor = read_librsf(&dir.join("SLAM/Corridor_Input.txt")).unwrap();
    assert_eq!(
        (corridor.odometry.len(), corridor.loops.len()),
        (22692, 10019)
    );
    assert_eq!(corridor.len(), 22692 + 10019);
    let above = corridor
        .loops
        .iter()
        .filter(|l| l.similarity >= 0.43)
        .count();
    assert_eq!(above, 1050, "PROVENANCE.md's count at libRSF's threshold");
    let hall = read_librsf(&dir.join("SLAM/Lecture_Hall_Input.txt")).unwrap();
    assert_eq!((hall.odometry.len(), hall.loops.len()), (13838, 5180));
    let gt = read_librsf(&dir.join("SLAM/Corridor_GT.txt")).unwrap();
    assert_eq!(gt.points.len(), 11346);
}
