//! Fixed-step history buffers for the model's time delays: actuator dead times (7.47), the three
//! crank-angle delays of the cylinder (7.20-7.28) and the plug-flow delay of a pipe receiver
//! (7.15, 7.16). With a fixed step the delayed values are deterministic functions of the input
//! history, so finite differences through them are consistent (mvem-anchors 9.8).

use std::collections::VecDeque;

use super::ad::Real;

/// Records of `K` values, one per time step `h`, newest first; lookups interpolate linearly.
#[derive(Debug, Clone)]
pub struct DelayLine<const K: usize, T = f64> {
    h: f64,
    cap: usize,
    buf: VecDeque<[T; K]>,
}

impl<const K: usize, T: Real> DelayLine<K, T> {
    /// A line that remembers at least `horizon` seconds at step `h`, pre-filled with `init`.
    pub fn new(h: f64, horizon: f64, init: [T; K]) -> Self {
        let cap = (horizon / h).ceil() as usize + 2;
        let mut buf = VecDeque::with_capacity(cap);
        buf.push_front(init);
        DelayLine { h, cap, buf }
    }

    /// Replaces the whole history by `v` (a steady state).
    pub fn fill(&mut self, v: [T; K]) {
        self.buf.clear();
        self.buf.push_front(v);
    }

    pub fn push(&mut self, v: [T; K]) {
        if self.buf.len() == self.cap {
            self.buf.pop_back();
        }
        self.buf.push_front(v);
    }

    /// The record `age` seconds older than the newest one (linear interpolation; clamped to the
    /// oldest record when the history is shorter, as before the start everything was steady).
    pub fn at(&self, age: f64) -> [T; K] {
        self.at_fields(age, u32::MAX)
    }

    /// [`DelayLine::at`] with the derivatives of the fields in the bit set `fields` only (bit
    /// j: field j): the others are constants of the same values. For a lookup of which only
    /// those fields feed a recorded value (the recording then skips the rest).
    pub fn at_fields(&self, age: f64, fields: u32) -> [T; K] {
        let k = (age.max(0.0) / self.h).max(0.0);
        let i = k.floor() as usize;
        let last = self.buf.len() - 1;
        if i >= last {
            return self.buf[last];
        }
        let f = k - i as f64;
        let (a, b) = (&self.buf[i], &self.buf[i + 1]);
        let mut out = [T::cst(0.0); K];
        for j in 0..K {
            out[j] = if !T::TAPED || fields & (1 << j) != 0 {
                a[j].lerp(b[j], f)
            } else {
                T::cst(a[j].val().lerp(b[j].val(), f))
            };
        }
        out
    }

    pub fn newest(&self) -> [T; K] {
        self.buf[0]
    }

    /// The same history over another scalar (values as constants).
    pub fn lift<U: Real>(&self) -> DelayLine<K, U> {
        self.map(&mut |v| U::cst(v.val()))
    }

    /// The same history with every value mapped by `f` (newest record first).
    pub fn map<U: Real>(&self, f: &mut impl FnMut(T) -> U) -> DelayLine<K, U> {
        DelayLine {
            h: self.h,
            cap: self.cap,
            buf: self.buf.iter().map(|r| r.map(&mut *f)).collect(),
        }
    }
}

/// The plug flow through the pipe part of a pipe receiver (7.15)-(7.16): each step records the
/// cumulative volume that entered and the burnt-gas fraction it carried; the fraction leaving the
/// pipe is the one that entered `V_p` of volume ago.
#[derive(Debug, Clone)]
pub struct TransportDelay<T = f64> {
    cum: T,
    /// (cumulative volume [m^3], burnt-gas fraction [-]), newest first.
    buf: VecDeque<(T, T)>,
    cap: usize,
}

impl<T: Real> TransportDelay<T> {
    pub fn new(h: f64, horizon: f64, x0: T) -> Self {
        let cap = (horizon / h).ceil() as usize + 2;
        let mut buf = VecDeque::with_capacity(cap);
        buf.push_front((T::cst(0.0), x0));
        TransportDelay {
            cum: T::cst(0.0),
            buf,
            cap,
        }
    }

    pub fn fill(&mut self, x: T) {
        self.buf.clear();
        self.cum = T::cst(0.0);
        self.buf.push_front((T::cst(0.0), x));
    }

    /// Records one step: `volume` [m^3] entered the pipe carrying burnt-gas fraction `x`.
    /// The same history over another scalar (values as constants).
    pub fn lift<U: Real>(&self) -> TransportDelay<U> {
        self.map(&mut |v| U::cst(v.val()))
    }

    /// The same pipe with every value mapped by `f` (the volume first, then the records).
    pub fn map<U: Real>(&self, f: &mut impl FnMut(T) -> U) -> TransportDelay<U> {
        TransportDelay {
            cum: f(self.cum),
            buf: self.buf.iter().map(|&(c, x)| (f(c), f(x))).collect(),
            cap: self.cap,
        }
    }

    pub fn push(&mut self, volume: T, x: T) {
        self.cum += volume.max(0.0);
        if self.buf.len() == self.cap {
            self.buf.pop_back();
        }
        self.buf.push_front((self.cum, x));
    }

    /// Burnt-gas fraction at the pipe/receiver intersection, x_bg,dt (7.15), for pipe volume `v_p`.
    pub fn delayed(&self, v_p: f64) -> T {
        let target = self.cum - v_p;
        let last = self.buf.len() - 1;
        if self.buf[last].0.val() >= target.val() {
            return self.buf[last].1;
        }
        // binary search for the first (newest-first) entry with cum <= target
        let (mut lo, mut hi) = (0usize, last);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if self.buf[mid].0.val() > target.val() {
                lo = mid
            } else {
                hi = mid
            }
        }
        let (c_new, x_new) = self.buf[lo];
        let (c_old, x_old) = self.buf[hi];
        if (c_new - c_old).val() <= 0.0 {
            return x_old;
        }
        x_old + (target - c_old) / (c_new - c_old) * (x_new - x_old)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn delay_line_interpolates_and_clamps() {
        let mut d = DelayLine::<1>::new(0.01, 0.1, [0.0]);
        for i in 1..=5 {
            d.push([i as f64]);
        }
        assert_eq!(d.at(0.0), [5.0]);
        assert!((d.at(0.015)[0] - 3.5).abs() < 1e-12);
        assert_eq!(d.at(10.0), [0.0]);
    }

    #[test]
    fn transport_delay_returns_what_entered_one_pipe_volume_ago() {
        let mut td = TransportDelay::new(0.001, 1.0, 0.0);
        // 1 l per step; fraction ramps with step number
        for i in 1..=100 {
            td.push(1e-3, i as f64);
        }
        // 10 l ago the fraction was that of step 90
        assert!((td.delayed(10e-3) - 90.0).abs() < 1e-9);
        assert!((td.delayed(10.5e-3) - 89.5).abs() < 1e-9);
        assert_eq!(td.delayed(1.0), 0.0);
    }
}
