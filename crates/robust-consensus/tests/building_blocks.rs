//! The building blocks' own tests (moved out of the library's modules so
//! that `cargo test` does not compile the library a second time as a
//! unit-test harness): reference values of the Bessel functions and the
//! Rice limits, the Stein solvers, the sweep axes and shards, the lane
//! generators, the instruction-set test of the lane kernels, the Perron
//! brackets, Arnoldi, the cone checks and the multi-input kernel. Each
//! module is named after the library module it tests.

mod channel_model {
    use robust_consensus::channel::model::*;

    #[test]
    fn bessel_reference_values() {
        // Abramowitz & Stegun table 9.8: e^{-x}I0(x), e^{-x}I1(x).
        assert!((bessel_ie(0, 1.0) - 0.4657596077).abs() < 1e-9);
        assert!((bessel_ie(1, 1.0) - 0.2079104154).abs() < 1e-9);
        assert!((bessel_ie(0, 10.0) - 0.1278333372).abs() < 1e-9);
        assert!((bessel_ie(1, 10.0) - 0.1212626814).abs() < 1e-9);
        // Either side of the switch between the series and the Hankel
        // expansion (values from scipy.special.ive).
        for (nu, z, want) in [
            (0, 50.0, 0.0565616266474542),
            (1, 50.0, 0.0559931238928954),
            (0, 60.0, 0.051611549173609855),
            (1, 60.0, 0.051179630189028734),
            (0, 200.0, 0.02822715994911192),
            (1, 200.0, 0.02815650339483292),
        ] {
            let got = bessel_ie(nu, z);
            assert!(
                (got - want).abs() < 1e-14 * want,
                "ν = {nu}, z = {z}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn rice_limits() {
        // Rayleigh: E R = √(πΩ)/2.
        let mu = rice_mean(0.0, 2.0);
        assert!((mu - (std::f64::consts::PI * 2.0).sqrt() / 2.0).abs() < 1e-14);
        let m = ChannelModel::Rice {
            k_factor: 0.0,
            omega: 1.0,
        };
        assert!((m.variance() - (4.0 / std::f64::consts::PI - 1.0)).abs() < 1e-13);
        // Strong line of sight: E R → √Ω, Var Δ ≈ 1/(2K).
        let m = ChannelModel::Rice {
            k_factor: 400.0,
            omega: 1.0,
        };
        assert!((m.mean() - 1.0).abs() < 1e-3);
        assert!((m.variance() * 800.0 - 1.0).abs() < 1e-2, "{}", m.variance());
    }
}

mod sweep_axis {
    use robust_consensus::sweep::axis::*;

    fn axis(name: &str, spec: &str) -> Result<Axis, AxisError> {
        let v: toml::Table = toml::from_str(&format!("x = {spec}")).unwrap();
        Axis::parse(name, &v["x"])
    }

    #[test]
    fn the_gain_axis_takes_words() {
        let a = axis("protocol.gain", r#"["mare", "exact-optimal"]"#).unwrap();
        assert_eq!(a.kind, FieldKind::Text);
        assert_eq!(a.values, vec![0.0, 1.0]);
        assert_eq!(
            (a.format(0), a.format(1)),
            ("mare".into(), "exact-optimal".into())
        );
        let mut t: toml::Table = toml::from_str("[protocol]\nalpha = 0.2").unwrap();
        a.set(&mut t, 1).unwrap();
        assert_eq!(t["protocol"]["gain"].as_str(), Some("exact-optimal"));
        for bad in [
            r#"["mare", "mare"]"#,
            r#"["best"]"#,
            "[1.0]",
            "[]",
            "{ from = 0, to = 1, steps = 2 }",
        ] {
            assert!(axis("protocol.gain", bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn ranges_lists_and_logs() {
        let a = axis("channel.variance", "{ from = 0.0, to = 3.0, steps = 31 }").unwrap();
        assert_eq!(a.values.len(), 31);
        assert_eq!(a.values[0], 0.0);
        assert_eq!(a.values[30], 3.0);
        assert!((a.values[10] - 1.0).abs() < 1e-15);
        let l = axis(
            "channel.input_variance",
            "{ from = 1e-3, to = 10, steps = 5, log = true }",
        )
        .unwrap();
        for (v, e) in l.values.iter().zip([1e-3, 1e-2, 1e-1, 1.0, 10.0]) {
            assert!((v / e - 1.0).abs() < 1e-12, "{v} vs {e}");
        }
        let g = axis("graph.agents", "[10, 20, 50]").unwrap();
        assert_eq!(g.kind, FieldKind::Integer);
        assert_eq!(g.format(2), "50");
        let r = axis("graph.agents", "{ from = 10, to = 1000, steps = 3, log = true }").unwrap();
        assert_eq!(r.values, vec![10.0, 100.0, 1000.0]);
        let m = axis("agent.A[1][2]", "[0.5, 1]").unwrap();
        assert_eq!(m.format(1), "1");
        assert_eq!(
            axis("protocol.alpha", "{ from = 0.2, to = 0.2, steps = 1 }")
                .unwrap()
                .values,
            vec![0.2]
        );
    }

    #[test]
    fn bad_axes_are_named() {
        for (name, spec, needle) in [
            ("graph.family", "[1, 2]", "not a numeric field"),
            ("graph.nodes", "[1, 2]", "not a numeric field"),
            ("channel..variance", "[1]", "dotted field name"),
            ("agent.A[0][1]", "[1]", "indices count from 1"),
            ("channel.variance", "[]", "empty"),
            (
                "channel.variance",
                "{ from = 0, to = 1, steps = 0 }",
                "at least 1 step",
            ),
            ("channel.variance", "{ from = 0, to = 1 }", "needs `steps`"),
            (
                "channel.variance",
                "{ from = 0, to = 1, steps = 3, stride = 2 }",
                "unknown key `stride`",
            ),
            (
                "channel.variance",
                "{ from = 0, to = 1, steps = 3, log = true }",
                "log range",
            ),
            ("channel.variance", "[0.1, \"high\"]", "value 2 is string"),
            ("channel.variance", "\"0.5\"", "give a list"),
            ("graph.agents", "[10, 12.5]", "not an integer"),
            ("graph.agents", "{ from = 10, to = 11, steps = 5 }", "repeats"),
        ] {
            let e = axis(name, spec).unwrap_err();
            assert_eq!(e.axis, name);
            assert!(e.to_string().contains(needle), "{name} = {spec}: {e}");
        }
    }

    #[test]
    fn values_are_written_at_their_path() {
        let mut t: toml::Table = toml::from_str(
            "[agent]\nA = [[1.0, 1.0], [0.0, 1.0]]\n[[channel.link]]\nfrom = 1\nto = 2\nvariance = 0.1\n",
        )
        .unwrap();
        axis("agent.A[2][1]", "[0.25]").unwrap().set(&mut t, 0).unwrap();
        axis("channel.link[1].variance", "[0.5]")
            .unwrap()
            .set(&mut t, 0)
            .unwrap();
        axis("protocol.alpha", "[0.3]").unwrap().set(&mut t, 0).unwrap();
        assert_eq!(t["agent"]["A"][1][0].as_float(), Some(0.25));
        assert_eq!(t["channel"]["link"][0]["variance"].as_float(), Some(0.5));
        assert_eq!(t["protocol"]["alpha"].as_float(), Some(0.3));
        let e = axis("agent.A[3][1]", "[1]").unwrap().set(&mut t, 0).unwrap_err();
        assert!(e.problem.contains("out of range"), "{e}");
    }
}

mod sweep_store {
    use robust_consensus::sweep::store::*;

    #[test]
    fn shards_partition_the_points() {
        assert_eq!(Shard::parse("2/5"), Ok(Shard { index: 2, count: 5 }));
        for bad in ["3/3", "a/b", "1", "-1/3", "0/0", "1/2/3"] {
            assert!(Shard::parse(bad).is_err(), "{bad}");
        }
        let total = 23;
        let mut seen = vec![0; total];
        for i in 0..5 {
            let s = Shard { index: i, count: 5 };
            let mine: Vec<usize> = (0..total).filter(|&p| s.contains(p)).collect();
            assert_eq!(mine.len(), s.size(total));
            for p in mine {
                seen[p] += 1;
            }
        }
        assert!(seen.iter().all(|&c| c == 1));
    }

    #[test]
    fn slurm_variables() {
        let env = |pairs: &'static [(&'static str, &'static str)]| {
            move |k: &str| pairs.iter().find(|(n, _)| *n == k).map(|(_, v)| v.to_string())
        };
        assert_eq!(Shard::from_slurm(env(&[])), Ok(None));
        assert_eq!(
            Shard::from_slurm(env(&[
                ("SLURM_ARRAY_TASK_ID", "3"),
                ("SLURM_ARRAY_TASK_COUNT", "16")
            ])),
            Ok(Some(Shard { index: 3, count: 16 }))
        );
        assert_eq!(
            Shard::from_slurm(env(&[
                ("SLURM_ARRAY_TASK_ID", "16"),
                ("SLURM_ARRAY_TASK_MIN", "1"),
                ("SLURM_ARRAY_TASK_COUNT", "16")
            ])),
            Ok(Some(Shard { index: 15, count: 16 }))
        );
        assert!(
            Shard::from_slurm(env(&[
                ("SLURM_ARRAY_TASK_ID", "16"),
                ("SLURM_ARRAY_TASK_COUNT", "16")
            ]))
            .is_err()
        );
    }
}

mod agent {
    use robust_consensus::agent::*;
    use robust_consensus::linalg::from_rows;

    #[test]
    fn double_integrator_facts() {
        let agent = Agent {
            a: from_rows(&[vec![1.0, 1.0], vec![0.0, 1.0]]),
            b: from_rows(&[vec![0.0], vec![1.0]]),
        };
        let f = agent.facts();
        assert!((f.mahler_measure - 1.0).abs() < 1e-7);
        assert!(f.stabilizable);
    }

    #[test]
    fn mahler_of_triangular_matrix_is_product_of_unstable_diagonal() {
        // Eigenvalues 2, -3, 0.5: M = 6.
        let a = from_rows(&[vec![2.0, 1.0, 4.0], vec![0.0, -3.0, 1.0], vec![0.0, 0.0, 0.5]]);
        assert!((mahler_measure(&a) - 6.0).abs() < 1e-12);
    }

    #[test]
    fn uncontrollable_unstable_mode_is_found() {
        // Mode 2 is not reached by B; mode 0.5 is not reached either but is stable.
        let a = from_rows(&[vec![2.0, 0.0, 0.0], vec![0.0, 0.5, 0.0], vec![0.0, 0.0, 1.5]]);
        let b = from_rows(&[vec![0.0], vec![0.0], vec![1.0]]);
        let mode = unstabilizable_mode(&a, &b).expect("not stabilizable");
        assert!((mode.re - 2.0).abs() < 1e-12);
        let b2 = from_rows(&[vec![1.0], vec![0.0], vec![1.0]]);
        assert!(unstabilizable_mode(&a, &b2).is_none());
    }
}

mod riccati_stein {
    use robust_consensus::linalg::from_rows;
    use robust_consensus::linalg::{Matrix, congruence, fro, scale};
    use robust_consensus::riccati::stein::*;

    fn residual(a: &Matrix, ak: &Matrix, gamma: f64, w: &Matrix, x: &Matrix) -> f64 {
        let r = x
            - scale(congruence(a.as_ref(), x.as_ref()).as_ref(), 1.0 - gamma)
            - scale(congruence(ak.as_ref(), x.as_ref()).as_ref(), gamma)
            - w;
        fro(r.as_ref()) / fro(x.as_ref())
    }

    #[test]
    fn kronecker_and_doubling_agree() {
        let a = from_rows(&[vec![1.0, 1.0, 0.0], vec![0.0, 1.0, 0.5], vec![0.2, 0.0, 0.9]]);
        let ak = from_rows(&[vec![0.5, 0.2, 0.0], vec![-0.1, 0.3, 0.1], vec![0.0, 0.2, 0.4]]);
        let w = from_rows(&[vec![2.0, 0.5, 0.0], vec![0.5, 1.0, 0.1], vec![0.0, 0.1, 3.0]]);
        for gamma in [1.0, 0.9, 0.7] {
            let x1 = solve_kronecker(&[(1.0 - gamma, &a), (gamma, &ak)], &w).unwrap();
            let x2 = solve_doubling(&a, &ak, gamma, &w).unwrap();
            assert!(residual(&a, &ak, gamma, &w, &x1) < 1e-13);
            assert!(residual(&a, &ak, gamma, &w, &x2) < 1e-13);
            assert!(fro((&x1 - &x2).as_ref()) < 1e-11 * fro(x1.as_ref()));
        }
    }

    #[test]
    fn scalar_stein_has_closed_form() {
        // x − f² x = y  ⇒  x = y / (1 − f²).
        let f = from_rows(&[vec![0.8]]);
        let y = from_rows(&[vec![1.0]]);
        let x = solve_stein_doubling(&f, &y).unwrap();
        assert!((x[(0, 0)] - 1.0 / 0.36).abs() < 1e-13);
        assert!(solve_stein_doubling(&from_rows(&[vec![1.1]]), &y).is_none());
    }
}

mod limits {
    use robust_consensus::limits::*;

    #[test]
    fn impossible_reservations_are_errors() {
        let e = filled(usize::MAX / 16, 0.0f64, "the states").unwrap_err();
        assert_eq!(e.what, "the states");
        assert!(e.to_string().starts_with("cannot allocate"));
        assert!(with_capacity::<[f64; 8]>(usize::MAX / 128, "x").is_err());
        assert_eq!(filled(3, 1u8, "x").unwrap(), vec![1, 1, 1]);
    }
}

mod simulation_lanes {
    use robust_consensus::simulation::lanes::*;

    #[test]
    fn ln_and_exp_match_std() {
        let mut worst: f64 = 0.0;
        for i in 1..20000 {
            let u = i as f64 / 20000.0;
            let want = u.ln();
            worst = worst.max((ln(u) - want).abs() / want.abs().max(1e-300));
        }
        assert!(worst < 4e-16, "ln: {worst}");
        for u in [1e-300, 2.0f64.powi(-53), 0.5, 0.9999999] {
            assert!((ln(u) - u.ln()).abs() <= 4e-16 * u.ln().abs().max(1.0), "{u}");
        }
        let mut worst: f64 = 0.0;
        for i in -8000..8000 {
            let t = i as f64 / 16.0 + 1e-3;
            worst = worst.max((exp(t) - t.exp()).abs() / t.exp());
        }
        assert!(worst < 4e-16, "exp: {worst}");
    }

    /// The tables satisfy their definition: every layer (and the base strip
    /// with the tail) has area V, and the top layer closes at f = 1.
    #[test]
    fn ziggurat_tables_have_equal_layers() {
        let z = &*ZIGGURAT;
        let f = |x: f64| (-0.5 * x * x).exp();
        // ∫_R^∞ e^{−x²/2} dx = √(π/2)·erfc(R/√2).
        let tail = (std::f64::consts::PI / 2.0).sqrt() * (1.0 - erf(ZIG_R / std::f64::consts::SQRT_2));
        assert!((ZIG_R * f(ZIG_R) + tail - ZIG_AREA).abs() < 1e-12, "base strip");
        assert_eq!(z.x[1], ZIG_R);
        for i in 1..LAYERS - 1 {
            let area = z.x[i] * (f(z.x[i + 1]) - f(z.x[i]));
            assert!((area - ZIG_AREA).abs() < 1e-12, "layer {i}: {area}");
            assert!(z.x[i + 1] < z.x[i] && (z.f[i] - f(z.x[i])).abs() < 1e-15);
        }
        let top = z.x[LAYERS - 1] * (1.0 - f(z.x[LAYERS - 1]));
        assert!((top - ZIG_AREA).abs() < 1e-9 * ZIG_AREA, "top layer {top}");
        assert!((z.x[0] * f(ZIG_R) - ZIG_AREA).abs() < 1e-15, "base width");
    }

    /// The AVX-512 fill and the lane-by-lane fill give the same bits,
    /// including the rare wedge and tail draws (3.2 million normals reach
    /// the tail beyond R about 80 times).
    #[test]
    fn every_fill_gives_the_same_bits() {
        let seeds = std::array::from_fn(|l| 11 + 3 * l as u64);
        let mut reference = LaneRng::new(seeds);
        let mut out_ref = vec![[0.0; LANES]; 50_000];
        for _ in 0..8 {
            reference.fill_normals_by_lane(&mut out_ref);
        }
        let mut tails = 0;
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx512f") {
            let mut fast = LaneRng::new(seeds);
            let mut out = vec![[0.0; LANES]; 50_000];
            let mut again = LaneRng::new(seeds);
            let mut out_again = vec![[0.0; LANES]; 50_000];
            for _ in 0..8 {
                // SAFETY: checked just above.
                unsafe { fast.fill_normals_avx512(&mut out) };
                again.fill_normals_by_lane(&mut out_again);
                assert!(
                    out.iter()
                        .flatten()
                        .zip(out_again.iter().flatten())
                        .all(|(a, b)| a.to_bits() == b.to_bits())
                );
                tails += out.iter().flatten().filter(|v| v.abs() >= ZIG_R).count();
            }
            assert!(fast.same_state(&reference));
            assert!(tails > 20, "{tails} tail draws");
        }
    }

    #[test]
    fn lane_generator_matches_the_reference_xoshiro() {
        use rand::{RngCore, SeedableRng};
        let seeds: [u64; LANES] = std::array::from_fn(|l| [1u64, 2, 3, 99][l % 4] + 1000 * (l as u64 / 4));
        let mut lanes = LaneRng::new(seeds);
        for (l, &seed) in seeds.iter().enumerate() {
            let st = xoshiro_state(seed);
            let mut bytes = [0u8; 32];
            for w in 0..4 {
                bytes[8 * w..8 * w + 8].copy_from_slice(&st[w].to_le_bytes());
            }
            let mut reference = rand_xoshiro::Xoshiro256PlusPlus::from_seed(bytes);
            let mut copy = lanes.clone();
            for _ in 0..100 {
                assert_eq!(copy.next_u64()[l], reference.next_u64());
            }
        }
        let _ = lanes.next_u64();
    }

    #[test]
    fn normals_have_the_normal_law() {
        let mut g = LaneRng::new(std::array::from_fn(|l| 7 + l as u64));
        let n = 400_000;
        let mut xs = Vec::with_capacity(n);
        let mut buf = vec![[0.0; LANES]; 1000];
        while xs.len() < n {
            g.fill_normals(&mut buf);
            xs.extend(buf.iter().flatten());
        }
        let m = xs.iter().sum::<f64>() / n as f64;
        let v = xs.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / n as f64;
        let k4 = xs.iter().map(|x| (x - m).powi(4)).sum::<f64>() / n as f64;
        // Standard errors: 1/√n, √2/√n, √96/√n.
        let se = 1.0 / (n as f64).sqrt();
        assert!(m.abs() < 5.0 * se, "mean {m}");
        assert!((v - 1.0).abs() < 5.0 * 2f64.sqrt() * se, "variance {v}");
        assert!((k4 - 3.0).abs() < 5.0 * 96f64.sqrt() * se, "fourth moment {k4}");
        // Kolmogorov–Smirnov against Φ (erf from the series; 1.63/√n is the 1 % level).
        xs.sort_by(f64::total_cmp);
        let phi = |x: f64| 0.5 * (1.0 + erf(x / std::f64::consts::SQRT_2));
        let d = xs
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                let f = phi(x);
                (f - i as f64 / n as f64)
                    .abs()
                    .max(((i + 1) as f64 / n as f64 - f).abs())
            })
            .fold(0.0, f64::max);
        assert!(d < 1.63 / (n as f64).sqrt(), "KS distance {d}");
    }

    /// erf by its Taylor series (|x| ≤ 3) or the continued fraction of erfc.
    fn erf(x: f64) -> f64 {
        let a = x.abs();
        let r = if a < 3.0 {
            let mut term = a;
            let mut sum = a;
            let mut k = 0.0;
            while term.abs() > 1e-17 * sum.abs() {
                k += 1.0;
                term *= -a * a / k;
                sum += term / (2.0 * k + 1.0);
            }
            sum * 2.0 / std::f64::consts::PI.sqrt()
        } else {
            let mut f = 0.0;
            for k in (1..60).rev() {
                f = k as f64 / 2.0 / (a + f);
            }
            1.0 - (-a * a).exp() / std::f64::consts::PI.sqrt() / (a + f)
        };
        r.copysign(x)
    }
}

mod simulation_lane_kernel {
    use robust_consensus::analysis::{AnalyzeOptions, analyze_with};
    use robust_consensus::scenario::{InitialState, Scenario};
    use robust_consensus::simulation::testing::{Isa, facts, lane_block};
    use robust_consensus::simulation::{NoiseSampling, RunOptions, RunRecord, Simulator, lanes};

    /// 3-D double integrators (n = 6, m = 3) on a random geometric graph.
    const DRONES: &str = "[agent]\n\
        A = [[1,0.1,0,0,0,0],[0,1,0,0,0,0],[0,0,1,0.1,0,0],[0,0,0,1,0,0],[0,0,0,0,1,0.1],[0,0,0,0,0,1]]\n\
        B = [[0.005,0,0],[0.1,0,0],[0,0.005,0],[0,0.1,0],[0,0,0.005],[0,0,0.1]]\n\
        [graph]\ntopology = \"undirected\"\nagents = 400\nfamily = \"random-geometric\"\nradius = 0.1\nseed = 7\n\
        [channel]\nvariance = 0.4\n[protocol]\nalpha = 0.04\ndelta = 0.9\n";

    /// Double integrators on a random geometric graph of 700 agents (in
    /// the generator's draw order: numbered at random).
    const GEOMETRIC_700: &str = "[agent]\nA = [[1.0, 0.2], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n\
        [graph]\ntopology = \"undirected\"\nagents = 700\nfamily = \"random-geometric\"\nradius = 0.08\nseed = 3\n\
        [channel]\nvariance = 0.2\n[protocol]\nalpha = 0.02\ndelta = 0.9\n";

    /// A ring lattice of 3-state agents that switches to a thinner graph
    /// (`[channel]` and the second mode's overrides to follow).
    const SWITCHING_HEAD: &str = "[agent]\nA = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 0.9]]\nB = [[0.0], [0.0], [1.0]]\n\
        [graph]\ntopology = \"undirected\"\nagents = 300\nfamily = \"ring-lattice\"\nneighbors = 3\n\
        [protocol]\nalpha = 0.05\ndelta = 0.9\n";
    const SWITCHING_MODES: &str = "[markov]\ntransition = [[0.8, 0.2], [0.3, 0.7]]\n\
        [[markov.mode]]\nname = \"full\"\n[[markov.mode]]\nname = \"thin\"\n\
        [markov.mode.graph]\nfamily = \"watts-strogatz\"\nneighbors = 2\nrewire = 0.3\nseed = 5\n";

    /// The AVX-512, AVX2 and plain builds of the lane kernels give the same
    /// bits (what makes results independent of the machine's vector unit),
    /// for one, two and three inputs.
    #[test]
    fn every_instruction_set_gives_the_same_bits() {
        // Two of a scenario's links with variances of their own.
        let two_links = |text: &str| -> String {
            let s = Scenario::from_toml(text, std::path::Path::new(".")).unwrap();
            s.graph
                .edges()
                .iter()
                .take(2)
                .zip([0.6, 0.05])
                .map(|(e, v)| {
                    format!(
                        "[[channel.link]]\nfrom = {}\nto = {}\nvariance = {v}\n",
                        e.0 + 1,
                        e.1 + 1
                    )
                })
                .collect()
        };
        let geometric_links = two_links(GEOMETRIC_700);
        const REGULAR_206: &str = "[agent]\nA = [[1.0, 0.2], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n\
             [graph]\ntopology = \"undirected\"\nagents = 206\nfamily = \"random-regular\"\ndegree = 4\nseed = 5\n\
             [channel]\nvariance = 0.2\n[protocol]\nalpha = 0.02\ndelta = 0.9\n";
        let regular_links = two_links(REGULAR_206);
        let scenarios = [
            robust_consensus::scenario::PAPER_EXAMPLE.to_string(),
            robust_consensus::scenario::PAPER_EXAMPLE.replace("variance = 1.5", "model = \"dropout\"\ndelivery = 0.7"),
            // Band links in the middle chunks, input noise, a state of
            // dimension 3.
            "[agent]\nA = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 0.9]]\nB = [[0.0], [0.0], [1.0]]\n\
             [graph]\ntopology = \"undirected\"\nagents = 200\nfamily = \"ring-lattice\"\nneighbors = 2\n\
             [channel]\nvariance = 0.3\ninput_variance = 0.05\n[protocol]\nalpha = 0.05\ndelta = 0.9\n"
                .to_string(),
            // Unequal link variances (the per-link sums), degrees 2 to 9.
            "[agent]\nA = [[1.0, 0.2], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n\
             [graph]\ntopology = \"undirected\"\nagents = 150\nfamily = \"watts-strogatz\"\nneighbors = 4\nrewire = 0.4\nseed = 3\n\
             [channel]\nvariance = 0.2\n[[channel.link]]\nfrom = 2\nto = 1\nvariance = 0.6\n\
             [[channel.link]]\nfrom = 7\nto = 9\nvariance = 0.05\n[protocol]\nalpha = 0.02\ndelta = 0.9\n"
                .to_string(),
            // One variance on an irregular graph (degrees 1 to 20): the
            // link sums of four agents side by side, over the largest
            // degree of the four, masked; 203 agents, so the last chunk
            // has three left over.
            "[agent]\nA = [[1.0, 0.2], [0.0, 1.0]]\nB = [[0.0], [1.0]]\n\
             [graph]\ntopology = \"undirected\"\nagents = 203\nfamily = \"random-geometric\"\nradius = 0.15\nseed = 9\n\
             [channel]\nvariance = 0.2\ninput_variance = 0.05\n[protocol]\nalpha = 0.02\ndelta = 0.9\n"
                .to_string(),
            // A random 4-regular graph of 206 agents: the link sums of
            // eight agents of one degree side by side without masks, of four
            // where fewer than eight are left in the last chunk (14 agents),
            // and one by one for its last two; with input noise, and with
            // variances of their own on two links.
            REGULAR_206.replace("[protocol]", "input_variance = 0.05\n[protocol]"),
            REGULAR_206.replace("[protocol]", &format!("{regular_links}[protocol]")),
            // A random geometric graph of 700 agents numbered at random: the
            // link sums in the Cuthill–McKee order of their own pass (and
            // the grouped sums elsewhere), one variance and per-link ones.
            GEOMETRIC_700.to_string(),
            GEOMETRIC_700.replace("[protocol]", &format!("{geometric_links}[protocol]")),
            // Two inputs: a coupled 3-state agent on a path (agents of
            // degree 1: a rank-one covariance), input noise, per-link
            // variances.
            "[agent]\nA = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.3], [0.1, 0.0, 1.0]]\nB = [[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]\n\
             [graph]\ntopology = \"undirected\"\nagents = 300\nfamily = \"path\"\n\
             [channel]\nvariance = 0.3\ninput_variance = 0.05\n[[channel.link]]\nfrom = 2\nto = 1\nvariance = 0.6\n\
             [protocol]\nalpha = 0.2\ndelta = 0.5\n"
                .to_string(),
            // Three inputs: 3-D double integrators (decoupled axes) on a
            // random geometric graph, one variance; and under dropout.
            DRONES.to_string(),
            DRONES.replace("variance = 0.4", "model = \"dropout\"\ndelivery = 0.7"),
            // Two inputs under dropout with input noise (the AVX2 dropout
            // links of two inputs).
            "[agent]\nA = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.3], [0.1, 0.0, 1.0]]\nB = [[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]\n\
             [graph]\ntopology = \"undirected\"\nagents = 300\nfamily = \"watts-strogatz\"\nneighbors = 3\nrewire = 0.3\nseed = 4\n\
             [channel]\nmodel = \"dropout\"\ndelivery = 0.6\ninput_variance = 0.05\n[protocol]\nalpha = 0.1\ndelta = 0.5\n"
                .to_string(),
            // Two inputs, a row of zeros in `A` and in `B`: that state is
            // `0·x₀` (a signed zero) at every step, which the AVX-512 step's
            // masked multiply-adds must round as the sparse rows do.
            "[agent]\nA = [[1.0, 0.1, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.1], [0.0, 0.0, 0.0, 1.0]]\n\
             B = [[0.1, 0.0], [0.0, 0.0], [0.0, 0.005], [0.0, 0.1]]\n\
             [graph]\ntopology = \"undirected\"\nagents = 300\nfamily = \"watts-strogatz\"\nneighbors = 3\nrewire = 0.3\nseed = 4\n\
             [channel]\nvariance = 0.3\n[protocol]\nalpha = 0.1\ndelta = 0.5\n"
                .to_string(),
            // Markov switching in the lanes: two modes with different
            // graphs (a link table of their union, masked per lane) and
            // variances, input noise, a state of dimension 3 (the AVX-512
            // chunks) and of dimension 5 (the generic loop).
            format!(
                "{SWITCHING_HEAD}[channel]\nvariance = 0.3\ninput_variance = 0.05\n{SWITCHING_MODES}\
                 [markov.mode.channel]\nvariance = 0.6\n"
            ),
            format!(
                "{}[channel]\nvariance = 0.3\n{SWITCHING_MODES}",
                SWITCHING_HEAD
                    .replace("[[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.0, 0.0, 0.9]]", "[[1,0.1,0,0,0],[0,1,0.1,0,0],[0,0,1,0,0],[0,0,0,0.95,0.1],[0,0,0,0,0.9]]")
                    .replace("[[0.0], [0.0], [1.0]]", "[[0],[0],[0.1],[0],[0.1]]")
            ),
            // And under dropout, one delivery per mode.
            format!(
                "{SWITCHING_HEAD}[channel]\nmodel = \"dropout\"\ndelivery = 0.9\n{SWITCHING_MODES}\
                 [markov.mode.channel]\ndelivery = 0.5\n"
            ),
            // Markov switching of multi-input agents (the generic loop with
            // the union links masked per lane), Gaussian links under a
            // variance per mode: two inputs with input noise; three inputs
            // (drones) with a thinner graph in the second mode.
            format!(
                "{}[channel]\nvariance = 0.3\ninput_variance = 0.05\n{SWITCHING_MODES}\
                 [markov.mode.channel]\nvariance = 0.6\n",
                SWITCHING_HEAD.replace("[[0.0], [0.0], [1.0]]", "[[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]")
            ),
            format!(
                "{DRONES}[markov]\ntransition = [[0.8, 0.2], [0.3, 0.7]]\n[[markov.mode]]\nname = \"near\"\n\
                 [[markov.mode]]\nname = \"far\"\n[markov.mode.graph]\nradius = 0.07\n[markov.mode.channel]\nvariance = 0.8\n"
            ),
            // Links with variances of their own in the first mode (the
            // masked AVX-512 links read each lane's mode's variance; the
            // second mode names its model, so it drops them), one and two
            // inputs.
            format!(
                "{SWITCHING_HEAD}[channel]\nvariance = 0.3\n[[channel.link]]\nfrom = 2\nto = 1\nvariance = 0.9\n\
                 [[channel.link]]\nfrom = 5\nto = 4\nvariance = 0.0\n{SWITCHING_MODES}\
                 [markov.mode.channel]\nmodel = \"gaussian\"\nvariance = 0.6\n"
            ),
            format!(
                "{}[channel]\nvariance = 0.3\n[[channel.link]]\nfrom = 2\nto = 1\nvariance = 0.9\n{SWITCHING_MODES}\
                 [markov.mode.channel]\nmodel = \"gaussian\"\nvariance = 0.6\n",
                SWITCHING_HEAD.replace("[[0.0], [0.0], [1.0]]", "[[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]]")
            ),
            // Mixed kinds (a Gaussian mode and a dropout mode) with input
            // noise in one mode only (the generic loop), one and three
            // inputs.
            format!(
                "{SWITCHING_HEAD}[channel]\nvariance = 0.3\n{SWITCHING_MODES}\
                 [markov.mode.channel]\nmodel = \"dropout\"\ndelivery = 0.7\ninput_variance = 0.05\n"
            ),
            format!(
                "{DRONES}[markov]\ntransition = [[0.8, 0.2], [0.3, 0.7]]\n[[markov.mode]]\nname = \"near\"\n\
                 [[markov.mode]]\nname = \"far\"\n[markov.mode.graph]\nradius = 0.07\n[markov.mode.channel]\n\
                 model = \"dropout\"\ndelivery = 0.6\ninput_variance = 0.05\n"
            ),
            // And drones under dropout, one delivery per mode.
            format!(
                "{}[markov]\ntransition = [[0.8, 0.2], [0.3, 0.7]]\n[[markov.mode]]\nname = \"near\"\n\
                 [[markov.mode]]\nname = \"far\"\n[markov.mode.graph]\nradius = 0.07\n[markov.mode.channel]\ndelivery = 0.5\n",
                DRONES.replace("variance = 0.4", "model = \"dropout\"\ndelivery = 0.8")
            ),
            // Two inputs, a leader and noise-free links, five states.
            "[agent]\nA = [[1,0.1,0,0,0],[0,1,0.1,0,0],[0,0,1,0,0],[0,0,0,1,0.1],[0,0,0,0,1]]\n\
             B = [[0,0],[0,0],[0.1,0],[0,0],[0,0.1]]\n\
             [graph]\ntopology = \"leader-follower\"\nagents = 280\nfamily = \"path\"\npinned = [2]\n\
             [channel]\nvariance = 0.0\n[protocol]\nalpha = 0.3\ndelta = 0.9\n"
                .to_string(),
        ];
        for text in &scenarios {
            let s = Scenario::from_toml(text, std::path::Path::new(".")).unwrap();
            let opts_a = AnalyzeOptions {
                exact: false,
                ..AnalyzeOptions::default()
            };
            let (_, design) = analyze_with(&s, opts_a).unwrap();
            let sim = Simulator::new(&s, &design, NoiseSampling::Aggregated);
            let f = facts(&sim);
            assert!(f.vectorised);
            if text.contains("agents = 200") {
                // The middle chunks of the ring lattice run the band's
                // loads, the first and the last (its ends) the general ones.
                assert_eq!(f.band, 2);
                assert_eq!(f.banded, [false, true, true, false]);
            }
            // The traversal order where it brings the links much closer
            // together, and only there.
            let ordered = !f.order.is_empty();
            assert_eq!(ordered, text.contains("agents = 700"), "{text}");
            if ordered {
                // A permutation of the agents that brings linked agents at
                // least 8 times closer together (mean |p(i) − p(j)|).
                let na = s.graph.agents();
                let mut pos = vec![usize::MAX; na];
                for (p, &i) in f.order.iter().enumerate() {
                    assert_eq!(pos[i as usize], usize::MAX, "agent {i} twice");
                    pos[i as usize] = p;
                }
                assert!(pos.iter().all(|&p| p < na));
                let span = |at: &dyn Fn(usize) -> usize| -> usize {
                    s.graph.edges().iter().map(|&(i, j)| at(i).abs_diff(at(j))).sum()
                };
                assert!(8 * span(&|i| pos[i]) <= span(&|i| i));
            }
            if text.contains("agents = 206") {
                assert!(f.band == 0 && f.degrees.iter().all(|&d| d == 4));
                assert_eq!(f.uniform_var, !text.contains("channel.link"));
            }
            if text.contains("agents = 203") {
                assert!(f.uniform_var && f.band == 0);
                assert!(f.degrees.iter().min() < Some(&4) && f.degrees.iter().max() > Some(&12));
            }
            if text.contains("channel.link") && s.markov.is_some() {
                // Each union link's variance in each mode.
                assert!(f.mode_link_var);
            } else if text.contains("channel.link") && s.agent.inputs() == 1 && !text.contains("agents = 206")
            {
                assert!(!f.uniform_var);
                // Both the unrolled degrees and the general loop.
                assert!(f.degrees.iter().any(|&d| d <= 8) && f.degrees.iter().any(|&d| d > 8));
            }
            let mut opts = RunOptions::from_scenario(&s);
            opts.steps = 60;
            opts.x0 = InitialState::Random { scale: 1.0 };
            // The sample paths of two runs: the states themselves, signed
            // zeros included (the relative states and `D(k)` are sums).
            opts.save_runs = 2;
            let recorded: Vec<usize> = (0..=opts.steps).collect();
            let (na, n) = (s.graph.agents(), s.agent.states());
            let runs = 0..lanes::LANES - 1;
            let mut rel_plain = vec![0.0; recorded.len() * na * n];
            let plain = lane_block(&sim, Isa::Plain, runs.clone(), &opts, &recorded, &mut rel_plain).unwrap();
            let bits = |r: &[RunRecord]| -> Vec<Vec<u64>> {
                r.iter()
                    .map(|x| {
                        x.disagreement
                            .iter()
                            .chain(&x.path)
                            .map(|v| v.to_bits())
                            .collect()
                    })
                    .collect()
            };
            assert!(plain.iter().all(|r| r.disagreement.len() == opts.steps + 1));
            #[cfg(target_arch = "x86_64")]
            for (isa, present) in [
                (
                    Isa::Avx2,
                    std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma"),
                ),
                (Isa::Avx512, std::is_x86_feature_detected!("avx512f")),
            ] {
                if !present {
                    continue;
                }
                let mut rel = vec![0.0; recorded.len() * na * n];
                let out = lane_block(&sim, isa, runs.clone(), &opts, &recorded, &mut rel).unwrap();
                assert_eq!(bits(&out), bits(&plain), "{isa:?}");
                assert!(
                    rel.iter()
                        .zip(&rel_plain)
                        .all(|(a, b)| a.to_bits() == b.to_bits()),
                    "{isa:?}: relative states"
                );
            }
        }
    }
}

mod exact_perron {
    use robust_consensus::exact::perron::perron;
    use robust_consensus::linalg::Matrix;

    #[test]
    fn a_defective_triangular_root_is_bracketed_tightly() {
        // Lower triangular, equal diagonal 0.7: a Jordan block of size 30.
        let d = 30;
        let m = Matrix::from_fn(d, d, |i, j| match i.checked_sub(j) {
            Some(0) => 0.7,
            Some(1) => 0.4,
            Some(2) => 0.1,
            _ => 0.0,
        });
        let p = perron(&m, None, 1e-14, 5000);
        assert!(p.lower <= 0.7 && 0.7 <= p.upper, "{} {}", p.lower, p.upper);
        assert!(p.upper - p.lower <= 1e-12, "{} {}", p.lower, p.upper);
    }

    #[test]
    fn an_irreducible_matrix_with_a_small_gap_is_bracketed() {
        // A directed cycle with a weak chord: spectral gap near zero.
        let d = 40;
        let m = Matrix::from_fn(d, d, |i, j| {
            if (i + 1) % d == j {
                1.0
            } else if i == 0 && j == 0 {
                1e-3
            } else {
                0.0
            }
        });
        let p = perron(&m, None, 1e-14, 5000);
        let rho = robust_consensus::linalg::spectral_radius(m.as_ref());
        assert!(p.lower <= rho * (1.0 + 1e-12) && rho <= p.upper * (1.0 + 1e-12));
        assert!(p.upper - p.lower <= 1e-10 * rho, "{} {}", p.lower, p.upper);
    }
}

mod exact_multi_input {
    use rand::{Rng, SeedableRng};
    use robust_consensus::exact::model::Coordinates;
    use robust_consensus::exact::model::MomentModel;
    use robust_consensus::exact::multi_input::*;
    use robust_consensus::linalg::Matrix;

    fn model(n: usize, m: usize, rng: &mut impl Rng) -> MomentModel {
        MomentModel {
            agents: 1,
            n,
            a: Matrix::zeros(n, n),
            m,
            b: (0..n * m).map(|_| rng.random_range(-1.0..1.0)).collect(),
            k: (0..n * m).map(|_| rng.random_range(-1.0..1.0)).collect(),
            alpha: 1.0,
            laplacian: Vec::new(),
            projected: false,
            coordinates: Coordinates::Projected,
            symmetric: true,
            groups: Vec::new(),
            terms: Vec::new(),
        }
    }

    /// Three double-integrator blocks `[[c, 0.1], [0, c]]` moved by `eps`:
    /// eigenvector matrices from well-conditioned (`eps` large) to
    /// near-defective.
    fn near_jordan(n: usize, eps: f64, rng: &mut impl Rng) -> Vec<f64> {
        let mut f = vec![0.0; n * n];
        for i in 0..n {
            f[i * n + i] = 0.97;
            if i % 2 == 0 && i + 1 < n {
                f[i * n + i + 1] = 0.1;
            }
        }
        f.iter_mut().for_each(|x| *x += eps * rng.random_range(-1.0..1.0));
        f
    }

    /// The diagonal kernel block against the Kronecker elimination (a
    /// second algorithm), for every accepted mode: to 1e-12 of the largest
    /// entry; and an exactly defective mode is left to the elimination.
    #[test]
    fn the_diagonal_kernel_matches_the_kronecker_elimination() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut accepted = 0;
        for (n, m) in [(6, 3), (4, 2), (5, 2), (2, 2)] {
            for trial in 0..100 {
                let md = model(n, m, &mut rng);
                let eps = 10f64.powf(-(trial as f64) * 6.0 / 100.0);
                let f = near_jordan(n, eps, &mut rng);
                let g: Vec<f64> = (0..n * n)
                    .map(|i| 0.3 * rng.random_range(-1.0..1.0) + if i % (n + 1) == 0 { 0.5 } else { 0.0 })
                    .collect();
                let (Some(dk), Some(dl)) = (diagonalise(&md, &f), diagonalise(&md, &g)) else {
                    continue;
                };
                accepted += 1;
                let mut w = Vec::new();
                // θ above the pairs' mean dynamics (near it both algorithms
                // lose the digits the Stein equation's conditioning costs).
                let radius = |d: &Diagonal| d.lambda.iter().map(|l| l.norm()).fold(0.0, f64::max);
                let top = radius(&dk).max(radius(&dl));
                for theta in [1.1 * top * top, 2.0 * top * top] {
                    for (a, b, da, db) in [(&f, &g, &dk, &dl), (&f, &f, &dk, &dk), (&g, &f, &dl, &dk)] {
                        let r = kernel_block(&md, a, b, theta, &mut w).unwrap();
                        let e = kernel_block_diagonal(da, db, m * m, theta).unwrap();
                        let top = r.iter().fold(0.0f64, |x, y| x.max(y.abs()));
                        let err = r.iter().zip(&e).fold(0.0f64, |x, (p, q)| x.max((p - q).abs()));
                        assert!(err <= 1e-12 * top, "n {n} m {m} eps {eps:e}: {err:e} of {top:e}");
                    }
                }
            }
        }
        assert!(accepted > 150, "{accepted}");
        let md = model(6, 3, &mut rng);
        assert!(diagonalise(&md, &near_jordan(6, 0.0, &mut rng)).is_none());
    }
}

mod exact_frobenius {
    use robust_consensus::exact::frobenius::components;

    #[test]
    fn a_chain_splits_into_singletons_and_a_cycle_stays_whole() {
        // 0 → 1 → 2 → 3 (a chain), then 4 ⇄ 5.
        let arcs = [vec![1], vec![2], vec![3], vec![], vec![5], vec![4]];
        let c = components(6, |i| arcs[i].clone());
        assert_eq!(c.len(), 5);
        assert!(c.contains(&vec![4, 5]));
        // Reverse topological order: 3 before 2 before 1 before 0.
        let pos = |v: usize| c.iter().position(|b| b.contains(&v)).unwrap();
        assert!(pos(3) < pos(2) && pos(2) < pos(1) && pos(1) < pos(0));
        let ring = [vec![1], vec![2], vec![0]];
        assert_eq!(components(3, |i| ring[i].clone()), vec![vec![0, 1, 2]]);
    }
}

mod exact_cone {
    use robust_consensus::exact::cone::*;
    use robust_consensus::linalg::Matrix;

    /// `W ↦ Σ_i a_i W a_iᵀ` on one block: its spectral radius is that of
    /// `Σ_i a_i ⊗ a_i`.
    #[test]
    fn a_sum_of_congruences_is_bracketed() {
        let m = 2;
        let lay = Layout::new(m);
        let a = [[0.6, 0.3, -0.2, 0.5], [0.1, -0.4, 0.7, 0.2]];
        let q = lay.q();
        let mut mat = Matrix::zeros(2 * q, 2 * q);
        // Two groups coupled both ways.
        for (h, g, ai) in [(0, 0, 0), (0, 1, 1), (1, 0, 1), (1, 1, 0)] {
            robust_consensus::exact::operator::add_congruence(&mut mat, &lay.pairs, m, h, g, &a[ai], 1.0);
        }
        let kron = Matrix::from_fn(8, 8, |i, j| {
            // vec over (group, r, s): block (h, g) = a ⊗ a.
            let (h, g) = (i / 4, j / 4);
            let ai = if h == g { 0 } else { 1 };
            let (r, s, p, pp) = ((i % 4) / 2, (i % 4) % 2, (j % 4) / 2, (j % 4) % 2);
            a[ai][r * 2 + p] * a[ai][s * 2 + pp]
        });
        let rho = robust_consensus::linalg::spectral_radius(kron.as_ref());
        let p = perron(&mat, m, None, 1e-14, 5000);
        assert!(
            p.lower <= rho * (1.0 + 1e-12) && rho <= p.upper * (1.0 + 1e-12),
            "{} {} {}",
            p.lower,
            rho,
            p.upper
        );
        assert!(p.upper - p.lower <= 1e-10 * rho, "{} {}", p.lower, p.upper);
    }
}

mod exact_switching_search {
    use robust_consensus::exact::switching::testing::{WIDTHS, inverse_mobius, narrowest, warm_start};
    use robust_consensus::linalg::Matrix;

    /// Three points of `s(f) = (2 + 3f)/(1 + f/2)` give its value at 0,
    /// 2, and points that repeat give none.
    #[test]
    fn the_inverse_mobius_step_is_exact_on_a_mobius_function() {
        let s = |f: f64| (2.0 + 3.0 * f) / (1.0 + 0.5 * f);
        let pts = [-0.3, 0.1, 0.7].map(|f| (f, s(f)));
        let g0 = inverse_mobius(pts).expect("determined");
        assert!((g0 - 2.0).abs() < 1e-12, "{g0}");
        assert!(inverse_mobius([(0.1, 1.0), (0.1, 1.0), (0.2, 3.0)]).is_none());
    }

    /// The search finds the narrowest passing width on either side of
    /// 1e-5, in few probes, and none where no width passes.
    #[test]
    fn the_narrowest_width_is_found_from_1e_5() {
        for edge in WIDTHS {
            let mut probes = 0;
            let found = narrowest(&mut |w| {
                probes += 1;
                w >= edge
            });
            assert_eq!(found, Some(edge));
            assert!(probes <= 5, "{probes} probes for {edge}");
        }
        assert_eq!(narrowest(&mut |_| false), None);
    }

    /// A tuple quadratic in the parameter, `X(p) = C₀ + pC₁ + p²C₂`:
    /// the warm start through three well-spaced points is `X(p)` itself
    /// (to rounding), inside and outside them; with two points, or where
    /// the others crowd the nearest one, the line or the nearest tuple.
    #[test]
    fn warm_starts_extrapolate_a_quadratic_tuple() {
        let x = |p: f64| {
            vec![
                Matrix::from_fn(3, 3, |i, j| {
                    1.0 + (i + j) as f64 + p * (i * j) as f64 + p * p * (i as f64 - j as f64).abs()
                }),
                Matrix::from_fn(3, 3, |i, j| if i == j { 2.0 - p + 0.5 * p * p } else { 0.1 * p }),
            ]
        };
        let gap = |a: &[Matrix], b: &[Matrix]| {
            a.iter()
                .zip(b)
                .map(|(u, v)| {
                    (0..3)
                        .flat_map(|i| (0..3).map(move |j| (i, j)))
                        .map(|(i, j)| (u[(i, j)] - v[(i, j)]).abs())
                        .fold(0.0, f64::max)
                })
                .fold(0.0, f64::max)
        };
        let at = |ps: &[f64]| ps.iter().map(|&p| (p, x(p))).collect::<Vec<_>>();
        for p in [1.5, 2.2, 3.7, 0.3] {
            let g = gap(&warm_start(&at(&[1.0, 2.0, 3.0]), p), &x(p));
            assert!(g < 1e-12, "at {p}: {g}");
        }
        // Two points: the line through them (exact on the linear part
        // only, so off by the quadratic term).
        let line = warm_start(&at(&[1.0, 2.0]), 3.0);
        let want: Vec<Matrix> = x(1.0)
            .iter()
            .zip(x(2.0))
            .map(|(a, b)| a * faer::Scale(-1.0) + b * faer::Scale(2.0))
            .collect();
        assert!(gap(&line, &want) < 1e-12);
        // Points a hair from the nearest one are passed over: the nearest
        // tuple itself.
        let crowded = warm_start(&at(&[1.0, 1.0 + 1e-9]), 2.0);
        assert!(gap(&crowded, &x(1.0 + 1e-9)) < 1e-15);
    }
}

mod exact_arnoldi {
    use faer::Mat;
    use robust_consensus::exact::arnoldi::*;

    /// A non-negative, non-symmetric matrix (a positive operator, like the
    /// switching operators) whose spectrum crowds below its Perron root:
    /// the diagonal `0.999 − 0.4(i/n)²` plus small non-negative couplings
    /// in both directions. The rightmost eigenvalue to 1e-10 against
    /// faer's dense eigenvalues, in far fewer applications than the power
    /// method's thousands.
    #[test]
    fn the_perron_root_of_a_clustered_positive_matrix() {
        let n = 200;
        let a = Mat::<f64>::from_fn(n, n, |i, j| {
            let h = ((i * 7919 + j * 104_729) % 1009) as f64 / 1009.0;
            if i == j {
                0.999 - 0.4 * (i as f64 / n as f64).powi(2)
            } else if j == i + 1 {
                0.003 * h
            } else if i == j + 1 || (i * j) % 17 == 3 {
                0.001 * h
            } else {
                0.0
            }
        });
        let eig = a.eigen().unwrap();
        let s = eig.S().column_vector();
        let want = (0..n).map(|i| s[i].re).fold(f64::NEG_INFINITY, f64::max);
        let mut apply = |x: &[f64], y: &mut [f64]| {
            for (i, yi) in y.iter_mut().enumerate() {
                *yi = (0..n).map(|j| a[(i, j)] * x[j]).sum();
            }
        };
        let start = vec![1.0; n];
        let pair = rightmost(&mut apply, &start, 1e-12, 20_000).expect("converged");
        assert!(
            (pair.theta - want).abs() <= 1e-10 * want,
            "{} vs {want}",
            pair.theta
        );
        assert!(pair.applications < 1000, "{} applications", pair.applications);
        // The Perron vector has one sign.
        let sign = pair.x[0].signum();
        assert!(pair.x.iter().all(|v| v * sign > -1e-10), "a Perron vector");
    }

    /// A long vector (40 000 entries: many slices of the slice-major
    /// basis, the last one short, and the passes on all threads): the
    /// diagonal `a_i = 0.9 − 0.3(i/n)²` plus the positive rank-one
    /// coupling `c·uuᵀ`, whose eigenvalues solve the secular equation
    /// `1 = c Σ u_i²/(θ − a_i)`; its largest root (above `max a_i`, found
    /// by bisection) to 1e-10, and the same bits on one thread and two.
    #[test]
    fn the_rightmost_root_of_a_long_operator_on_any_thread_count() {
        let n = 40_000;
        let a: Vec<f64> = (0..n)
            .map(|i| 0.9 - 0.3 * (i as f64 / n as f64).powi(2))
            .collect();
        let u: Vec<f64> = (0..n).map(|i| 1.0 + ((i * 7919) % 101) as f64 / 101.0).collect();
        let c = 0.02 / n as f64;
        let secular = |t: f64| 1.0 - c * a.iter().zip(&u).map(|(ai, ui)| ui * ui / (t - ai)).sum::<f64>();
        let (mut lo, mut hi) = (0.9 + 1e-12, 2.0);
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if secular(mid) < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let want = 0.5 * (lo + hi);
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let mut apply = |x: &[f64], y: &mut [f64]| {
                    let s: f64 = u.iter().zip(x).map(|(ui, xi)| ui * xi).sum();
                    for ((yi, xi), (ai, ui)) in y.iter_mut().zip(x).zip(a.iter().zip(&u)) {
                        *yi = ai * xi + c * s * ui;
                    }
                };
                rightmost(&mut apply, &vec![1.0; n], 1e-12, 5_000).expect("converged")
            })
        };
        let (one, two) = (run(1), run(2));
        // At least one thick restart (61 applications here).
        assert!(one.applications > BASIS, "{} applications", one.applications);
        assert!(
            (one.theta - want).abs() <= 1e-10 * want,
            "{} vs {want}",
            one.theta
        );
        assert_eq!(one.theta.to_bits(), two.theta.to_bits());
        assert_eq!(one.applications, two.applications);
        assert!(one.x.iter().zip(&two.x).all(|(p, q)| p.to_bits() == q.to_bits()));
    }
}
