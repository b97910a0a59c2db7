//! The throughput ceilings of this core for the instructions the lane kernels are made of: 4-lane
//! (ymm) divides, square roots, fused multiply-adds, multiplies and adds, each as a long run of
//! independent operations (enough chains to hide the latency). Together with the instruction counts of
//! a kernel's hot loop they give its roofline: the time the core needs at least for the divides and
//! square roots (one divider) and for the other floating-point instructions (the FP pipes).
//!
//! ```text
//! cargo run --release --example roofline
//! ```
//!
//! Prints nanoseconds per instruction (per core, one thread); the last two rows are latencies (one
//! dependent chain), the others throughputs. Needs AVX2 and FMA; elsewhere it says so
//! and exits.

use std::time::Instant;

/// Instructions per measurement run: long enough that the timer's resolution does not matter.
const REPEATS: usize = 20_000_000;

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    /// Runs `n` rounds of `CHAINS` independent dependency chains of one instruction; returns a value
    /// that depends on every result, so that nothing is optimised away.
    macro_rules! chains {
        ($name:ident, $chains:expr, |$a:ident, $b:ident, $c:ident| $op:expr) => {
            #[target_feature(enable = "avx2,fma")]
            #[allow(unused_variables)] // not every instruction takes both operands
            pub unsafe fn $name(n: usize) -> f64 {
                let $b = _mm256_set1_pd(0.999_999_9);
                let $c = _mm256_set1_pd(1e-9);
                let mut acc = [_mm256_set1_pd(1.5); $chains];
                for _ in 0..n {
                    for $a in acc.iter_mut() {
                        let x = *$a;
                        *$a = {
                            let $a = x;
                            $op
                        };
                    }
                }
                let mut sum = _mm256_setzero_pd();
                for a in acc {
                    sum = _mm256_add_pd(sum, a);
                }
                let mut out = [0.0; 4];
                // SAFETY: `out` holds the 4 lanes that are stored.
                unsafe { _mm256_storeu_pd(out.as_mut_ptr(), sum) };
                out.iter().sum()
            }
        };
    }

    chains!(div, 8, |a, b, c| _mm256_div_pd(a, b));
    chains!(sqrt, 8, |a, b, c| _mm256_sqrt_pd(a));
    chains!(fma, 12, |a, b, c| _mm256_fmadd_pd(a, b, c));
    chains!(mul, 12, |a, b, c| _mm256_mul_pd(a, b));
    chains!(add, 12, |a, b, c| _mm256_add_pd(a, c));
    // One chain: the latency, in place of the throughput (an add takes 3 cycles on the AMD cores of
    // docs/benchmarks.md, so this row also gives the clock).
    chains!(add_latency, 1, |a, b, c| _mm256_add_pd(a, c));
    chains!(fma_latency, 1, |a, b, c| _mm256_fmadd_pd(a, b, c));
    // Half multiply-adds, half adds: the mix of the kernels, where the adds can go to other pipes.
    chains!(fma_add, 12, |a, b, c| _mm256_add_pd(
        _mm256_fmadd_pd(a, b, c),
        c
    ));
}

fn main() {
    #[cfg(target_arch = "x86_64")]
    {
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            eprintln!("roofline: this CPU has no AVX2 and FMA; nothing to measure");
            std::process::exit(1);
        }
        type Kernel = unsafe fn(usize) -> f64;
        // (instruction, chains, instructions per chain and round, kernel)
        let cases: [(&str, usize, usize, Kernel); 8] = [
            ("vdivpd ymm", 8, 1, x86::div),
            ("vsqrtpd ymm", 8, 1, x86::sqrt),
            ("vfmadd ymm", 12, 1, x86::fma),
            ("vmulpd ymm", 12, 1, x86::mul),
            ("vaddpd ymm", 12, 1, x86::add),
            ("vfmadd + vaddpd ymm", 12, 2, x86::fma_add),
            ("vaddpd ymm, one chain (latency)", 1, 1, x86::add_latency),
            ("vfmadd ymm, one chain (latency)", 1, 1, x86::fma_latency),
        ];
        println!("| instruction | ns per instruction (best of 5) | instructions per ns |");
        println!("|---|---|---|");
        for (name, chains, per, kernel) in cases {
            let rounds = REPEATS / (chains * per);
            let mut best = f64::INFINITY;
            let mut sink = 0.0;
            for _ in 0..5 {
                let clock = Instant::now();
                // SAFETY: AVX2 and FMA were detected above.
                sink += unsafe { kernel(rounds) };
                best = best.min(clock.elapsed().as_secs_f64());
            }
            let per_instruction = best * 1e9 / (rounds * chains * per) as f64;
            println!(
                "| {name} | {per_instruction:.3} | {:.2} |",
                1.0 / per_instruction
            );
            std::hint::black_box(sink);
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        eprintln!("roofline: measures x86-64 instructions only");
        std::process::exit(1);
    }
}
