//! Property tests of the CSV format: hostile bytes never panic the parser, and every finite
//! table survives `write` then `parse` bit for bit.

use calib_worker::csv;
use calib_worker::meta::DatasetKind;
use calib_worker::table::Table;
use proptest::prelude::*;

const KINDS: [DatasetKind; 4] = [
    DatasetKind::Static,
    DatasetKind::Transient,
    DatasetKind::Table,
    DatasetKind::Derived,
];

/// Parses with every kind. A success must be a consistent table (the accessors do not panic
/// and every column has `rows()` values).
fn parse_all_kinds(bytes: &[u8]) {
    for kind in KINDS {
        if let Ok(t) = csv::parse(bytes, kind) {
            assert!(t.rows() > 0);
            assert!(
                t.columns()
                    .all(|(_, c)| c.len() == t.rows() && c.iter().all(|v| v.is_finite()))
            );
            if let Some(l) = t.labels() {
                assert_eq!(l.len(), t.rows());
            }
            for r in 0..t.rows() {
                let _ = t.point_id(r);
            }
        }
    }
}

/// Any finite f64: normal, subnormal and zero, of either sign.
fn finite() -> impl Strategy<Value = f64> {
    use proptest::num::f64::{NEGATIVE, NORMAL, POSITIVE, SUBNORMAL, ZERO};
    POSITIVE | NEGATIVE | NORMAL | SUBNORMAL | ZERO
}

/// Column names the format keeps exactly: start with `q` (no known column has a range rule
/// there), may hold spaces, commas and quotes inside (written quoted), end printable.
fn names(n: usize) -> impl Strategy<Value = Vec<String>> {
    proptest::collection::hash_set("q[a-z0-9_ ,\"]{0,8}[a-z0-9]", n).prop_map(|s| {
        let mut v: Vec<String> = s.into_iter().collect();
        v.sort();
        v
    })
}

/// A finite table of 1..8 rows, with 0..5 numeric columns and optional text labels (at least
/// one column or the labels).
fn tables() -> impl Strategy<Value = Table> {
    (1usize..8, 0usize..5, any::<bool>())
        .prop_filter("a table needs a column", |(_, cols, labels)| {
            *cols > 0 || *labels
        })
        .prop_flat_map(|(rows, cols, labels)| {
            let values = proptest::collection::vec(proptest::collection::vec(finite(), rows), cols);
            let labels = if labels {
                proptest::collection::vec("[A-Za-z][A-Za-z0-9 ,\"._-]{0,6}[A-Za-z0-9]", rows)
                    .prop_map(Some)
                    .boxed()
            } else {
                Just(None).boxed()
            };
            (Just(rows), names(cols), values, labels)
        })
        .prop_map(|(rows, names, values, labels)| {
            let mut t = Table::with_rows(rows);
            for (n, v) in names.into_iter().zip(values) {
                t.push(n, v);
            }
            if let Some(l) = labels {
                t.set_labels(l);
            }
            t
        })
}

/// A valid dataset of every kind at once: `t` increasing, `n_e`, `m_f` in range, `base_map`
/// 0/1, extra columns, optional labels.
fn valid_csv() -> impl Strategy<Value = Vec<u8>> {
    (1usize..6)
        .prop_flat_map(|rows| {
            (
                proptest::collection::vec(1e-3f64..1.0, rows),
                proptest::collection::vec(0.0f64..6000.0, rows),
                proptest::collection::vec(0.0f64..0.01, rows),
                proptest::collection::vec(any::<bool>(), rows),
                proptest::collection::vec(finite(), rows),
                proptest::option::of(proptest::collection::vec("[A-Z][0-9]{1,3}", rows)),
            )
        })
        .prop_map(|(dt, n_e, m_f, base, extra, labels)| {
            let rows = dt.len();
            let t_col = dt.iter().scan(0.0, |t, d| {
                *t += d;
                Some(*t)
            });
            let mut t = Table::with_rows(rows);
            t.push("t", t_col.collect());
            t.push("n_e", n_e);
            t.push("m_f", m_f);
            t.push(
                "base_map",
                base.into_iter()
                    .map(|b| if b { 1.0 } else { 0.0 })
                    .collect(),
            );
            t.push("q extra", extra);
            if let Some(l) = labels {
                t.set_labels(l);
            }
            csv::write(&t)
        })
}

/// Byte-level edits: delete, insert, replace, insert a token that matters to the format, truncate.
fn mutate(mut bytes: Vec<u8>, edits: &[(usize, u8, u8)]) -> Vec<u8> {
    const TOKENS: &[&[u8]] = &[
        b",",
        b"\"",
        b"\n",
        b"\r\n",
        b"\r",
        b"NaN",
        b"-inf",
        b"1e999",
        b"[rpm]",
        b"[",
        b"]",
        b"-",
        b" ",
        b"point_id",
        b"\xef\xbb\xbf",
        b"\xc3\xa9",
        b"\xff",
        b"\x00",
        b"\"\"",
        b",,",
    ];
    for &(at, op, byte) in edits {
        let i = if bytes.is_empty() {
            0
        } else {
            at % (bytes.len() + 1)
        };
        match op % 5 {
            0 if i < bytes.len() => {
                bytes.remove(i);
            }
            1 => bytes.insert(i, byte),
            2 if i < bytes.len() => bytes[i] = byte,
            3 => {
                let tok = TOKENS[byte as usize % TOKENS.len()];
                bytes.splice(i..i, tok.iter().copied());
            }
            4 => bytes.truncate(i),
            _ => {}
        }
    }
    bytes
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        parse_all_kinds(&bytes);
    }

    #[test]
    fn csv_like_text_never_panics(text in "[a-z_0-9,.\"\\[\\] eE+\\-\r\n\u{feff}é]{0,200}") {
        parse_all_kinds(text.as_bytes());
    }

    #[test]
    fn mutated_valid_csvs_never_panic(
        csv in valid_csv(),
        edits in proptest::collection::vec((any::<usize>(), any::<u8>(), any::<u8>()), 1..6),
    ) {
        for kind in KINDS {
            prop_assert!(csv::parse(&csv, kind).is_ok(), "the unmutated file is valid for {kind:?}");
        }
        let bytes = mutate(csv, &edits);
        parse_all_kinds(&bytes);
        // Whatever the parser accepts, it accepts again after writing, unchanged.
        if let Ok(t) = csv::parse(&bytes, DatasetKind::Table) {
            let back = csv::parse(&csv::write(&t), DatasetKind::Table).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert_eq!(csv::write(&back), csv::write(&t));
            prop_assert_eq!(back.labels(), t.labels());
        }
    }

    #[test]
    fn write_then_parse_round_trips_bits(t in tables()) {
        let back = csv::parse(&csv::write(&t), DatasetKind::Table).map_err(|e| TestCaseError::fail(e.to_string()))?;
        prop_assert_eq!(back.rows(), t.rows());
        prop_assert_eq!(back.names(), t.names());
        prop_assert_eq!(back.labels(), t.labels());
        for ((_, a), (_, b)) in t.columns().zip(back.columns()) {
            prop_assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()), "{:?} vs {:?}", a, b);
        }
    }
}
