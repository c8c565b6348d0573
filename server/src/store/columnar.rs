//! The stored form of a dataset: columns of little-endian f64, fast to read back
//! (no re-parsing of CSV text), plus the optional text `point_id` labels.
//!
//! Layout: magic `CALIBC1\0`, u64 rows, u32 column count, per column (u32 name length,
//! name bytes), u8 has-labels, then each column's `rows` f64 values, then per row
//! (u32 length, label bytes) when labelled.

use calib_worker::table::Table;

const MAGIC: &[u8; 8] = b"CALIBC1\0";

/// The size of [`encode`]'s output, without encoding.
pub fn encoded_len(t: &Table) -> usize {
    let names: usize = t.names().iter().map(|n| 4 + n.len()).sum();
    let labels: usize = t
        .labels()
        .map_or(0, |l| l.iter().map(|s| 4 + s.len()).sum());
    8 + 8 + 4 + names + 1 + t.rows() * t.names().len() * 8 + labels
}

pub fn encode(t: &Table) -> Vec<u8> {
    let mut out = Vec::with_capacity(encoded_len(t));
    write_to(t, &mut out).expect("writing to a Vec cannot fail");
    out
}

/// Writes the encoding to `out` as it goes (a large payload is never built in memory).
pub fn write_to(t: &Table, out: &mut impl std::io::Write) -> std::io::Result<()> {
    out.write_all(MAGIC)?;
    out.write_all(&(t.rows() as u64).to_le_bytes())?;
    out.write_all(&(t.names().len() as u32).to_le_bytes())?;
    for n in t.names() {
        out.write_all(&(n.len() as u32).to_le_bytes())?;
        out.write_all(n.as_bytes())?;
    }
    out.write_all(&[u8::from(t.labels().is_some())])?;
    for (_, c) in t.columns() {
        for v in c {
            out.write_all(&v.to_le_bytes())?;
        }
    }
    if let Some(labels) = t.labels() {
        for l in labels {
            out.write_all(&(l.len() as u32).to_le_bytes())?;
            out.write_all(l.as_bytes())?;
        }
    }
    Ok(())
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> anyhow::Result<&'a [u8]> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.b.len());
        let end = end.ok_or_else(|| anyhow::anyhow!("stored dataset is truncated"))?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn u32(&mut self) -> anyhow::Result<usize> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into()?) as usize)
    }
    fn string(&mut self) -> anyhow::Result<String> {
        let n = self.u32()?;
        Ok(String::from_utf8(self.take(n)?.to_vec())?)
    }
}

pub fn decode(b: &[u8]) -> anyhow::Result<Table> {
    let mut r = Reader { b, at: 0 };
    anyhow::ensure!(r.take(8)? == MAGIC, "stored dataset has an unknown format");
    let rows = u64::from_le_bytes(r.take(8)?.try_into()?) as usize;
    let ncol = r.u32()?;
    let names = (0..ncol)
        .map(|_| r.string())
        .collect::<anyhow::Result<Vec<_>>>()?;
    let labelled = r.take(1)?[0] == 1;
    let mut t = Table::with_rows(rows);
    for name in names {
        let raw = r.take(
            rows.checked_mul(8)
                .ok_or_else(|| anyhow::anyhow!("bad row count"))?,
        )?;
        let col = raw
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect();
        t.push(name, col);
    }
    if labelled {
        t.set_labels(
            (0..rows)
                .map(|_| r.string())
                .collect::<anyhow::Result<Vec<_>>>()?,
        );
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    #[test]
    fn round_trip() {
        let mut t = calib_worker::table::Table::from_columns(vec![
            ("a".into(), vec![1.0, -0.0, 1e-310]),
            ("b".into(), vec![f64::MAX, 2.5, 3.0]),
        ]);
        t.set_labels(vec!["x".into(), "y,z".into(), "".into()]);
        let bytes = super::encode(&t);
        assert_eq!(bytes.len(), super::encoded_len(&t));
        let back = super::decode(&bytes).unwrap();
        assert_eq!(back.labels(), t.labels());
        for ((_, a), (_, b)) in t.columns().zip(back.columns()) {
            assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()));
        }
        assert!(super::decode(&super::encode(&t)[..20]).is_err());
    }
}
