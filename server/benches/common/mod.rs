//! What the server's benches share: a tiny static set, order statistics and the store's
//! timestamps (included with `#[path]`; not a bench of its own).

// Each bench uses a part of this file.
#![allow(dead_code)]

/// 64 static points on an 8 x 8 grid of speed and fuel: a qss job of a few milliseconds.
pub fn qss_csv() -> Vec<u8> {
    let mut s = String::from("point_id,n_e,m_f,base_map,p_2,u_soi,nox,pm\n");
    let mut k = 0;
    for i in 0..8 {
        for j in 0..8 {
            k += 1;
            let (n, mf) = (1000.0 + 400.0 * i as f64, 0.4e-3 + 0.45e-3 * j as f64);
            s.push_str(&format!(
                "B{k},{n},{mf},1,{},-2,{},{}\n",
                1e5 + 2e7 * mf + 10.0 * n,
                0.01 * mf,
                0.5 + 100.0 * mf
            ));
        }
    }
    s.into_bytes()
}

/// (median, p90) of `v`.
pub fn stats(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(|a, b| a.total_cmp(b));
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.9))
}

/// Milliseconds since the epoch of `2026-12-18T06:37:40.123Z` (the store's timestamps).
pub fn ms_of(ts: &str) -> i64 {
    let n = |a: usize, b: usize| ts[a..b].parse::<i64>().unwrap();
    let (y, m, d) = (n(0, 4), n(5, 7), n(8, 10));
    // Days from the civil date (H. Hinnant's algorithm, as the store's formatter).
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    ((days * 24 + n(11, 13)) * 60 + n(14, 16)) * 60_000 + n(17, 19) * 1000 + n(20, 23)
}

/// `calib serve` in this process on a free loopback port with the SQLite file `db` and the
/// further `flags` (e.g. `--no-worker`, `--no-demo`).
pub async fn serve_in_process(db: &str, flags: &[&str]) -> calib_server::Running {
    use calib_server::config::{Cli, Command};
    use clap::Parser;
    let args = ["calib", "serve", "--addr", "127.0.0.1:0", "--db", db];
    let Command::Serve(cfg) = Cli::parse_from(args.iter().chain(flags)).command else {
        unreachable!("`serve` parses as the serve command")
    };
    let shutdown = tokio_util::sync::CancellationToken::new();
    calib_server::serve(cfg, shutdown).await.unwrap()
}
