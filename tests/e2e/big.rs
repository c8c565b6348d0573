//! Large inputs and what they cost, shared by the e2e tests and `server/benches/upload_limits.rs`
//! (which includes this file by path).

/// A one-row table CSV with `columns` columns.
pub fn wide_csv(columns: usize) -> Vec<u8> {
    let names: Vec<String> = (0..columns).map(|i| format!("c{i}")).collect();
    format!("{}\n{}\n", names.join(","), vec!["1"; columns].join(",")).into_bytes()
}

/// A transient CSV of about `bytes` bytes with 100 Hz values as a bench writes them.
pub fn transient_csv(bytes: usize) -> Vec<u8> {
    let mut s = String::with_capacity(bytes + 128);
    s.push_str("t,n_e,m_f,p_2,u_vtg,u_egr\n");
    let mut i = 0u64;
    while s.len() < bytes {
        let t = i as f64 * 0.01;
        s.push_str(&format!(
            "{t:.2},{:.3},{:.7},{:.1},{:.4},{:.4}\n",
            2000.0 + (t * 3.1).sin() * 300.0,
            0.001 + 1e-4 * (t * 7.3).cos(),
            1.1e5 + t / 3.0,
            0.5 + 0.3 * (t * 0.7).sin(),
            0.2 + 0.1 * (t * 1.3).cos(),
        ));
        i += 1;
    }
    s.into_bytes()
}

/// A table of one-digit values (`d,d,…`): 2 bytes of text per 8-byte value, the densest
/// the format allows, so the values alone are 4 bytes per uploaded byte.
pub fn one_digit_csv(bytes: usize) -> Vec<u8> {
    let cols = 32;
    let names: Vec<String> = (0..cols).map(|i| format!("c{i}")).collect();
    let row: Vec<String> = (0..cols).map(|c| (c % 10).to_string()).collect();
    let row = row.join(",") + "\n";
    let mut s = String::with_capacity(bytes + row.len());
    s.push_str(&(names.join(",") + "\n"));
    while s.len() < bytes {
        s.push_str(&row);
    }
    s.into_bytes()
}

/// The peak resident set (VmHWM) of process `pid`, in bytes.
pub fn peak_rss(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
        .expect("VmHWM in /proc/<pid>/status")
        * 1024
}
