//! A small measuring harness: run a closure many times, record each duration in an
//! hdrhistogram, and print one line with p50, p90, p99, max and the count.
//!
//! Benchmarks are binaries under `bench/src/bin/`, run with
//! `cargo run --release -p russ-bench --bin NAME`. They print; nothing asserts a time.

use hdrhistogram::Histogram;
use std::time::Instant;

/// Latency summary of one benchmark, in microseconds.
#[derive(Debug, Clone, Copy)]
pub struct Summary {
    pub count: u64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub max_us: f64,
}

impl Summary {
    pub fn from_histogram_ns(h: &Histogram<u64>) -> Self {
        let us = |ns: u64| ns as f64 / 1000.0;
        Summary {
            count: h.len(),
            p50_us: us(h.value_at_quantile(0.50)),
            p90_us: us(h.value_at_quantile(0.90)),
            p99_us: us(h.value_at_quantile(0.99)),
            max_us: us(h.max()),
        }
    }

    pub fn print(&self, name: &str) {
        println!(
            "{name:<40} n={:<7} p50={:>10.1} us  p90={:>10.1} us  p99={:>10.1} us  max={:>10.1} us",
            self.count, self.p50_us, self.p90_us, self.p99_us, self.max_us
        );
    }
}

/// A histogram of nanoseconds from 1 ns to 60 s with 3 significant digits.
pub fn histogram_ns() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3).expect("valid histogram bounds")
}

/// Runs `f` `warmup` times unmeasured, then `iterations` times measured, and prints the summary.
pub fn measure(name: &str, warmup: usize, iterations: usize, mut f: impl FnMut()) -> Summary {
    for _ in 0..warmup {
        f();
    }
    let mut h = histogram_ns();
    for _ in 0..iterations {
        let t0 = Instant::now();
        f();
        h.saturating_record(t0.elapsed().as_nanos() as u64);
    }
    let s = Summary::from_histogram_ns(&h);
    s.print(name);
    s
}
