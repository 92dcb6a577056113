//! The scalar reference kernel: one run at a time, one draw per channel,
//! any agent (`m ≥ 1`) and any channel model. Every fast kernel is tested
//! against it (`tests/simulation.rs`), and it runs what the lane kernels
//! do not cover (multi-input agents, Rice, uniform and Gilbert–Elliott
//! channels).

use super::*;

impl Simulator {
    /// One run; adds its relative states into `relative`.
    pub(super) fn one_run(
        &self,
        run: usize,
        opts: &RunOptions,
        recorded: &[usize],
        relative: &mut [f64],
    ) -> Result<RunRecord, OutOfMemory> {
        let (na, n, m) = (self.agents, self.n, self.m);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(run_seed(opts.seed, run as u64));
        let mut x = limits::filled(na * n, 0.0, "the states of a run")?;
        match &opts.x0 {
            InitialState::Given(v) => {
                for (i, xi) in v.iter().enumerate() {
                    x[i * n..(i + 1) * n].copy_from_slice(xi);
                }
            }
            InitialState::Random { scale } => {
                for xi in x.iter_mut() {
                    let z: f64 = rng.sample(StandardNormal);
                    *xi = scale * z;
                }
            }
        }
        let mut xn = limits::filled(na * n, 0.0, "the states of a run")?;
        let mut y = limits::filled(na * m, 0.0, "the inputs of a run")?;
        let mut u = limits::filled(na * m, 0.0, "the inputs of a run")?;
        let mut gains = vec![1.0; self.slot_sampler.len()];
        let mut bad = vec![false; self.slot_sampler.len()];
        // A switching network: the mode chain from its own generator, and
        // each mode's channel buffers.
        let sw = self.switching.as_deref();
        let mut chain = Xoshiro256PlusPlus::seed_from_u64(run_seed(opts.seed ^ MODE_CHAIN_SEED, run as u64));
        let mut mode = sw.map_or(0, |sw| Switching::pick(&sw.initial, chain.random::<f64>()));
        let mut mode_buffers: Vec<(Vec<f64>, Vec<bool>)> = sw.map_or(Vec::new(), |sw| {
            sw.modes
                .iter()
                .map(|m| (vec![1.0; m.slot_sampler.len()], vec![false; m.slot_sampler.len()]))
                .collect()
        });
        let mut modes = Vec::new();
        let keep_path = run < opts.save_runs;
        let mut path = if keep_path {
            let mut p = limits::with_capacity((opts.steps + 1) * na * n, "a saved run")?;
            p.extend_from_slice(&x);
            p
        } else {
            Vec::new()
        };
        let mut disagreement = limits::with_capacity(opts.steps + 1, "D(k) of a run")?;
        let mut diverged_at = None;
        let mut next_rec = 0;
        for k in 0..=opts.steps {
            let (d, norm2) = self.disagreement(&x);
            if !(d.is_finite() && norm2.is_finite()) || norm2 > DIVERGENCE_NORM2 {
                diverged_at = Some(k);
                break;
            }
            disagreement.push(d);
            if sw.is_some() {
                modes.push(mode as u8);
            }
            if next_rec < recorded.len() && recorded[next_rec] == k {
                let base = next_rec * na * n;
                for i in 0..na {
                    for c in 0..n {
                        relative[base + i * n + c] += x[i * n + c] - x[c];
                    }
                }
                next_rec += 1;
            }
            if k == opts.steps || (k % STOP_CHECK_STEPS == 0 && opts.stopped()) {
                break;
            }
            match sw {
                Some(sw) => {
                    let (g, b) = &mut mode_buffers[mode];
                    sw.modes[mode].step(&x, &mut xn, &mut y, &mut u, g, b, &mut rng);
                    mode = Switching::pick(&sw.transition[mode], chain.random::<f64>());
                }
                None => self.step(&x, &mut xn, &mut y, &mut u, &mut gains, &mut bad, &mut rng),
            }
            std::mem::swap(&mut x, &mut xn);
            if keep_path {
                path.extend_from_slice(&x);
            }
        }
        Ok(RunRecord {
            run,
            disagreement,
            diverged_at,
            path,
            modes,
        })
    }

    /// `D = Σ_i ‖x_i − c‖²` with the centre `c = x̄` (leader-follower:
    /// `c = x_1`, so `D = Σ_{i>1} ‖x_i − x_1‖²`), and the size `D + N‖c‖²`
    /// tested for divergence. For the mean centre the size is `‖x‖²`; for
    /// the leader's it lies between `‖x‖²/2` and `(3N + 2)‖x‖²`. It needs no
    /// second sum over the agents.
    pub(super) fn disagreement(&self, x: &[f64]) -> (f64, f64) {
        let (na, n) = (self.agents, self.n);
        let mut centre = [0.0f64; 16];
        let mut centre_v;
        let c: &mut [f64] = if n <= 16 {
            &mut centre[..n]
        } else {
            centre_v = vec![0.0; n];
            &mut centre_v
        };
        if self.leader_follower {
            c.copy_from_slice(&x[..n]);
        } else {
            for i in 0..na {
                for s in 0..n {
                    c[s] += x[i * n + s];
                }
            }
            c.iter_mut().for_each(|v| *v /= na as f64);
        }
        let mut d = 0.0;
        for i in 0..na {
            for s in 0..n {
                let e = x[i * n + s] - c[s];
                d += e * e;
            }
        }
        (d, d + na as f64 * c.iter().map(|v| v * v).sum::<f64>())
    }

    #[allow(clippy::too_many_arguments)]
    #[inline(never)]
    pub(super) fn step<R: RngCore>(
        &self,
        x: &[f64],
        xn: &mut [f64],
        y: &mut [f64],
        u: &mut [f64],
        gains: &mut [f64],
        bad: &mut [bool],
        rng: &mut R,
    ) {
        let (na, n, m) = (self.agents, self.n, self.m);
        // y_i = αK x_i.
        for i in 0..na {
            let xi = &x[i * n..(i + 1) * n];
            for r in 0..m {
                let row = &self.ak[r * n..(r + 1) * n];
                y[i * m + r] = row.iter().zip(xi).map(|(a, b)| a * b).sum();
            }
        }
        // The aggregated and the dropout loops below read one input per
        // agent; multi-input agents take the per-channel draws (the same
        // law: one gain per link for the whole input vector).
        let kernel = match self.kernel {
            Kernel::AggregatedGaussian | Kernel::Dropout if m > 1 => Kernel::General,
            k => k,
        };
        match kernel {
            Kernel::Deterministic => {
                for i in 0..na {
                    for r in 0..m {
                        let yi = y[i * m + r];
                        let mut acc = 0.0;
                        for e in self.in_start[i]..self.in_start[i + 1] {
                            acc += self.in_mean[e] * (yi - y[self.in_from[e] as usize * m + r]);
                        }
                        u[i * m + r] = acc;
                    }
                }
            }
            Kernel::AggregatedGaussian => {
                for i in 0..na {
                    let (s, e) = (self.in_start[i], self.in_start[i + 1]);
                    if s == e {
                        u[i] = 0.0;
                        continue;
                    }
                    let yi = y[i];
                    let mut s1 = 0.0;
                    let mut s2 = 0.0;
                    for (j, &v) in self.in_from[s..e].iter().zip(&self.in_var[s..e]) {
                        let c = yi - y[*j as usize];
                        s1 += c;
                        s2 += v * c * c;
                    }
                    let z: f64 = rng.sample(StandardNormal);
                    u[i] = s1 + s2.sqrt() * z;
                }
            }
            Kernel::Dropout => {
                let t = self.dropout_threshold;
                let mut bits = 0u64;
                let mut have = false;
                for i in 0..na {
                    let yi = y[i];
                    let mut acc = 0.0;
                    for &j in &self.in_from[self.in_start[i]..self.in_start[i + 1]] {
                        let r32 = if have {
                            have = false;
                            bits >> 32
                        } else {
                            bits = rng.next_u64();
                            have = true;
                            bits & 0xffff_ffff
                        };
                        let g = if r32 < t { 1.0 } else { 0.0 };
                        acc += g * (yi - y[j as usize]);
                    }
                    u[i] = acc;
                }
            }
            Kernel::General => {
                for (g, (smp, b)) in gains.iter_mut().zip(self.slot_sampler.iter().zip(bad.iter_mut())) {
                    *g = smp.draw(rng, b);
                }
                for i in 0..na {
                    for r in 0..m {
                        let yi = y[i * m + r];
                        let mut acc = 0.0;
                        for e in self.in_start[i]..self.in_start[i + 1] {
                            acc +=
                                gains[self.in_slot[e] as usize] * (yi - y[self.in_from[e] as usize * m + r]);
                        }
                        u[i * m + r] = acc;
                    }
                }
            }
        }
        if !self.input_sd.is_empty() {
            for i in 0..na {
                let z: f64 = rng.sample(StandardNormal);
                let g = 1.0 + self.input_sd[i] * z;
                u[i * m..(i + 1) * m].iter_mut().for_each(|v| *v *= g);
            }
        }
        // x_i ← A x_i + B u_i.
        for i in 0..na {
            let xi = &x[i * n..(i + 1) * n];
            let ui = &u[i * m..(i + 1) * m];
            for s in 0..n {
                let mut v = 0.0;
                for (a, xt) in self.a[s * n..(s + 1) * n].iter().zip(xi) {
                    v += a * xt;
                }
                for (b, ur) in self.b[s * m..(s + 1) * m].iter().zip(ui) {
                    v += b * ur;
                }
                xn[i * n + s] = v;
            }
        }
    }
}
