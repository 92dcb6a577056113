//! Per-step statistics of a Monte Carlo run set.
//!
//! * `D(k) = E Σ_i ‖x_i(k) − x̄(k)‖²` (x̄ the agents' average; leader-follower:
//!   `Σ_{i>1} ‖x_i(k) − x_1(k)‖²`, the leader being agent 1), estimated by the
//!   sample mean over the runs alive at step k, with the plain standard error
//!   `s/√R_k`.
//! * **Batch-means interval.** Under multiplicative noise `‖ξ(k)‖²` is a
//!   product of random factors: its distribution is heavy-tailed (close to
//!   log-normal, with a log-variance growing with k), the sample variance is
//!   dominated by rare runs that a finite sample mostly misses, and `s/√R`
//!   is optimistic. The runs are split into `G = min(20, R)` groups of
//!   consecutive runs; the interval is the overall mean ± `t_{0.975, G−1}`
//!   times the standard deviation of the group means over `√G`. Group means
//!   are closer to normal than single runs and the Student quantile accounts
//!   for estimating their spread from `G` values; it is the interval to read
//!   (the tests check that it covers the exact `D(k)`). The summary also
//!   reports the largest single run's share of the sum at the last step: a
//!   share near 1 says the estimate rests on one run.
//! * The mean of `x_i(k) − x_1(k)` per agent and component (Fig. 5) at the
//!   recorded steps, over the runs alive there.
//! * The empirical decay rate: `exp` of the least-squares slope of `ln D(k)`
//!   over the second half of the steps — comparable with the exact spectral
//!   radius ρ.
//! * Divergence: a run whose state is non-finite or exceeds 1e100 in norm
//!   (measured as `√(D + N‖c‖²)`, `c` the centre: exactly `‖x‖` for the
//!   mean, within a factor `√(3N + 2)` for the leader;
//!   `Simulator::disagreement`) stops; it counts in the statistics up to
//!   the step before.

use serde::Serialize;

/// One run's record.
#[derive(Debug, Clone)]
pub struct RunRecord {
    /// Run index.
    pub run: usize,
    /// `‖ξ(k)‖²` for `k = 0..` up to the last finite step.
    pub disagreement: Vec<f64>,
    /// The step at which the run diverged.
    pub diverged_at: Option<usize>,
    /// The full path (`(T+1) × N × n`, row-major), when saved.
    pub path: Vec<f64>,
    /// The mode at each step of `disagreement` (Markov switching; empty
    /// otherwise).
    pub modes: Vec<u8>,
}

/// A diverged run.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Divergence {
    /// Run index (from 0).
    pub run: usize,
    /// First step with a non-finite or too large state.
    pub step: usize,
}

/// Accumulators, merged run by run in run order.
#[derive(Debug, Clone)]
pub struct Statistics {
    runs: usize,
    steps: usize,
    agents: usize,
    n: usize,
    recorded: Vec<usize>,
    groups: usize,
    sum: Vec<f64>,
    sumsq: Vec<f64>,
    alive: Vec<usize>,
    group_sum: Vec<f64>,
    group_count: Vec<usize>,
    relative_sum: Vec<f64>,
    last: Vec<f64>,
    diverged: Vec<Divergence>,
    /// Markov switching: the number of modes, and the runs in each mode at
    /// each step (`[k·modes + s]`).
    modes: usize,
    occupancy: Vec<usize>,
}

/// The statistics of a run set.
#[derive(Debug, Clone)]
pub struct SimulationResult {
    /// `R`.
    pub runs: usize,
    /// `T`.
    pub steps: usize,
    /// Groups of the batch-means interval.
    pub groups: usize,
    /// `D(k)`, `k = 0..=T` (NaN where no run is alive).
    pub mean_square: Vec<f64>,
    /// Plain standard error.
    pub std_error: Vec<f64>,
    /// Batch-means interval.
    pub interval: Vec<[f64; 2]>,
    /// Runs alive at each step.
    pub alive: Vec<usize>,
    /// Steps at which the relative states are recorded.
    pub recorded_steps: Vec<usize>,
    /// Mean of `x_i − x_1`, `recorded × N × n` row-major.
    pub mean_relative: Vec<f64>,
    /// Diverged runs.
    pub diverged: Vec<Divergence>,
    /// `exp(slope of ln D)` over the second half of the steps.
    pub decay_rate: Option<f64>,
    /// The steps the decay rate is fitted over.
    pub decay_window: [usize; 2],
    /// The largest run's share of `Σ_r ‖ξ_r(T)‖²`.
    pub largest_share: Option<f64>,
    /// Saved runs (the first `save_runs`).
    pub saved: Vec<RunRecord>,
    /// Wall time of the runs, seconds.
    pub wall_seconds: f64,
    /// `links × R × T`.
    pub link_updates: f64,
    /// Markov switching: the fraction of the runs alive at step `k` that
    /// are in mode `s`, `[k][s]` (empty without switching).
    pub mode_occupancy: Vec<Vec<f64>>,
}

/// `t_{0.975, df}` for `df = 1..=19`.
const T975: [f64; 19] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
    2.120, 2.110, 2.101, 2.093,
];

/// The most groups of the batch-means interval.
pub const MAX_GROUPS: usize = 20;

impl Statistics {
    /// Empty accumulators.
    pub fn new(runs: usize, steps: usize, agents: usize, n: usize, recorded: Vec<usize>) -> Self {
        let groups = runs.clamp(1, MAX_GROUPS);
        let len = steps + 1;
        Statistics {
            runs,
            steps,
            agents,
            n,
            relative_sum: vec![0.0; recorded.len() * agents * n],
            recorded,
            groups,
            sum: vec![0.0; len],
            sumsq: vec![0.0; len],
            alive: vec![0; len],
            group_sum: vec![0.0; groups * len],
            group_count: vec![0; groups * len],
            last: Vec::with_capacity(runs),
            diverged: Vec::new(),
            modes: 0,
            occupancy: Vec::new(),
        }
    }

    /// Counts the runs in each of `modes` modes at every step (from the
    /// runs' [`RunRecord::modes`]).
    pub fn count_modes(&mut self, modes: usize) {
        self.modes = modes;
        self.occupancy = vec![0; (self.steps + 1) * modes];
    }

    /// The group of run `r`.
    fn group(&self, r: usize) -> usize {
        r * self.groups / self.runs.max(1)
    }

    /// Adds one run.
    pub fn add_run(&mut self, rec: &RunRecord) {
        let len = self.steps + 1;
        let g = self.group(rec.run);
        for (k, &d) in rec.disagreement.iter().enumerate() {
            self.sum[k] += d;
            self.sumsq[k] += d * d;
            self.alive[k] += 1;
            self.group_sum[g * len + k] += d;
            self.group_count[g * len + k] += 1;
        }
        if rec.disagreement.len() == len {
            self.last.push(rec.disagreement[len - 1]);
        }
        if self.modes > 0 {
            for (k, &s) in rec.modes.iter().enumerate() {
                self.occupancy[k * self.modes + s as usize] += 1;
            }
        }
        if let Some(step) = rec.diverged_at {
            self.diverged.push(Divergence { run: rec.run, step });
        }
    }

    /// Adds a block's sum of relative states.
    pub fn merge_relative(&mut self, part: &[f64]) {
        for (a, b) in self.relative_sum.iter_mut().zip(part) {
            *a += b;
        }
    }

    /// The final statistics.
    pub fn finish(self, saved: Vec<RunRecord>, wall_seconds: f64, link_updates: f64) -> SimulationResult {
        let len = self.steps + 1;
        let mut mean_square = vec![f64::NAN; len];
        let mut std_error = vec![f64::NAN; len];
        let mut interval = vec![[f64::NAN; 2]; len];
        for k in 0..len {
            let r = self.alive[k];
            if r == 0 {
                continue;
            }
            let rf = r as f64;
            let mean = self.sum[k] / rf;
            mean_square[k] = mean;
            if r > 1 {
                let var = ((self.sumsq[k] - rf * mean * mean) / (rf - 1.0)).max(0.0);
                std_error[k] = (var / rf).sqrt();
            }
            let means: Vec<f64> = (0..self.groups)
                .filter(|&g| self.group_count[g * len + k] > 0)
                .map(|g| self.group_sum[g * len + k] / self.group_count[g * len + k] as f64)
                .collect();
            let gq = means.len();
            if gq >= 2 {
                let gm = means.iter().sum::<f64>() / gq as f64;
                let gv = means.iter().map(|m| (m - gm) * (m - gm)).sum::<f64>() / (gq - 1) as f64;
                let half = T975[(gq - 2).min(T975.len() - 1)] * (gv / gq as f64).sqrt();
                interval[k] = [(mean - half).max(0.0), mean + half];
            }
        }
        let mean_relative = self
            .relative_sum
            .iter()
            .enumerate()
            .map(|(idx, s)| {
                let k = self.recorded[idx / (self.agents * self.n)];
                let r = self.alive[k];
                if r == 0 { f64::NAN } else { s / r as f64 }
            })
            .collect();
        let k0 = self.steps / 2;
        let pts: Vec<(f64, f64)> = (k0..len)
            .filter(|&k| mean_square[k].is_finite() && mean_square[k] > 0.0)
            .map(|k| (k as f64, mean_square[k].ln()))
            .collect();
        let decay_rate = (pts.len() >= 2).then(|| {
            let m = pts.len() as f64;
            let (sx, sy) = pts.iter().fold((0.0, 0.0), |(a, b), p| (a + p.0, b + p.1));
            let (mx, my) = (sx / m, sy / m);
            let (sxy, sxx) = pts.iter().fold((0.0, 0.0), |(a, b), p| {
                (a + (p.0 - mx) * (p.1 - my), b + (p.0 - mx) * (p.0 - mx))
            });
            (sxy / sxx).exp()
        });
        let mode_occupancy: Vec<Vec<f64>> = if self.modes == 0 {
            Vec::new()
        } else {
            (0..len)
                .map(|k| {
                    let r = self.alive[k].max(1) as f64;
                    (0..self.modes)
                        .map(|s| self.occupancy[k * self.modes + s] as f64 / r)
                        .collect()
                })
                .collect()
        };
        let total: f64 = self.last.iter().sum();
        let largest_share = (total > 0.0).then(|| self.last.iter().copied().fold(0.0, f64::max) / total);
        SimulationResult {
            runs: self.runs,
            steps: self.steps,
            groups: self.groups,
            mean_square,
            std_error,
            interval,
            alive: self.alive,
            recorded_steps: self.recorded,
            mean_relative,
            diverged: self.diverged,
            decay_rate,
            decay_window: [k0, self.steps],
            largest_share,
            saved,
            wall_seconds,
            link_updates,
            mode_occupancy,
        }
    }
}
