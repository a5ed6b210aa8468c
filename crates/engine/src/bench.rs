//! `nerfprior bench engine`: throughput of the engine's hot paths, each next to a
//! reference measured in the same run (plain `gemm` calls, a pure gather over the same
//! tables), so results are ratios that survive a noisy shared machine.
//!
//! Measured per thread count:
//! * the default SDF field (hash grid + small MLP) forward + backward, samples/s;
//! * the paper's NeuS SDF MLP (8×256, skip at 4, 6 frequencies) forward + backward;
//! * the TensoRF VM density + appearance lookup forward + backward, alone and with its
//!   144 → 27 appearance basis;
//! * per dense layer shape: GFLOP/s of one plain `gemm` call over the whole batch, and of
//!   the chunked calls the fused MLP makes;
//! * the fused MLP against the same network composed from whole-batch `gemm` calls;
//! * the hash-grid forward against a pure gather of the same corners.

use crate::encodings::{Encoding, Frequency, HashGrid, HashGridConfig, Rng, TensorfVm};
use crate::linalg::{matmul, View};
use crate::mlp::{Activation, Mlp, MlpConfig, Workspace};
use crate::parallel::add_assign;
use rayon::prelude::*;
use serde::Serialize;
use std::time::Instant;

/// Rows per chunk of the fused MLP passes (activations of a chunk stay in L2).
pub const CHUNK: usize = 256;

#[derive(Debug, Clone, Serialize)]
pub struct LayerRate {
    pub shape: String,
    pub rows: usize,
    /// One `gemm` call over all rows (gemm's own threading).
    pub gemm_gflops: f64,
    /// The same product as the fused MLP issues it: chunks of [`CHUNK`] rows in parallel.
    pub chunked_gflops: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct ThreadResult {
    pub threads: usize,
    pub avx512: bool,
    pub sdf_field_samples_per_s: f64,
    pub sdf_field_config: String,
    pub neus_mlp_samples_per_s: f64,
    /// Time the NeuS MLP's FLOPs would take at the measured plain-gemm rate, divided by the
    /// measured time (1 = as fast as gemm on the same FLOPs; target ≥ 0.5).
    pub neus_mlp_flop_efficiency: f64,
    /// Density (16 components) + appearance (48 components) VM lookup at 128³, forward + backward.
    pub tensorf_samples_per_s: f64,
    /// The same with the appearance basis matrix (144 → 27) forward + backward.
    pub tensorf_with_basis_samples_per_s: f64,
    /// Composed-from-gemm time / fused time for the default SDF field's MLP (≥ 1: fused is faster).
    pub mlp_vs_gemm_ratio: f64,
    /// The same for the NeuS MLP.
    pub neus_mlp_vs_gemm_ratio: f64,
    pub hashgrid_forward_samples_per_s: f64,
    pub gather_samples_per_s: f64,
    /// Hash-grid forward throughput / pure gather throughput (target ≥ 0.5).
    pub hashgrid_vs_gather_ratio: f64,
    pub layers: Vec<LayerRate>,
}

#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    pub results: Vec<ThreadResult>,
}

/// Median wall time of `reps` runs of `f` after three warm-up runs. Training runs for
/// thousands of steps, so the steady state is what matters: the first passes over fresh
/// buffers pay page faults and the kernel's huge-page set-up (measured: the first pass of
/// the SDF field is ~1.7× slower than the fifth).
fn median_time(reps: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..3 {
        f();
    }
    let mut t: Vec<f64> = (0..reps.max(1))
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(|a, b| a.total_cmp(b));
    t[t.len() / 2]
}

/// Times `a` and `b` alternately `reps` times (after a warm-up of each) and returns the
/// median of `b`'s time and `a`'s time and the median of the per-pair ratios time(b)/time(a).
/// Alternating keeps both under the same load on a shared, noisy machine.
fn paired_times(reps: usize, mut a: impl FnMut(), mut b: impl FnMut()) -> (f64, f64, f64) {
    a();
    b();
    let mut ta = Vec::new();
    let mut tb = Vec::new();
    let mut ratio = Vec::new();
    for _ in 0..reps.max(1) {
        let s = Instant::now();
        a();
        let x = s.elapsed().as_secs_f64();
        let s = Instant::now();
        b();
        let y = s.elapsed().as_secs_f64();
        ta.push(x);
        tb.push(y);
        ratio.push(y / x);
    }
    let med = |mut v: Vec<f64>| {
        v.sort_by(|p, q| p.total_cmp(q));
        v[v.len() / 2]
    };
    (med(ta), med(tb), med(ratio))
}

/// Sample positions along random rays through the unit cube, in ray order (the order a
/// renderer produces them: spatially coherent).
pub fn ray_samples(n: usize, per_ray: usize, seed: u64) -> Vec<f32> {
    let mut r = Rng::new(seed);
    let mut x = Vec::with_capacity(n * 3);
    while x.len() < n * 3 {
        let o = [r.range(0.0, 1.0), r.range(0.0, 1.0), r.range(0.0, 1.0)];
        let mut d = [r.normal(), r.normal(), r.normal()];
        let l = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-6);
        d.iter_mut().for_each(|v| *v /= l);
        for s in 0..per_ray {
            let t = s as f32 / per_ray as f32 * 0.5;
            for k in 0..3 {
                x.push((o[k] + d[k] * t).rem_euclid(1.0));
            }
        }
    }
    x.truncate(n * 3);
    x
}

/// The default SDF field's MLP: [x, grid features] → 64 → 1 SDF + 15 features, one hidden
/// layer as NeuS2 and Instant-NSR use behind a hash grid (the grid carries the detail).
pub fn default_sdf_mlp(grid_features: usize) -> MlpConfig {
    MlpConfig {
        input: 3 + grid_features,
        output: 16,
        hidden: 64,
        hidden_layers: 1,
        activation: Activation::Softplus { beta: 100.0 },
        output_activation: Activation::None,
        skips: vec![],
        weight_norm: false,
    }
}

/// Fused forward + backward of an MLP over all rows in parallel chunks, with a synthetic
/// output gradient (ones); writes ∂L/∂input into `d_in` when given, returns the reduced
/// weight gradient.
pub fn fused_mlp_pass(mlp: &Mlp, w: &[f32], input: &[f32], d_in: Option<&mut [f32]>) -> Vec<f32> {
    let id = mlp.config.input;
    let n = input.len() / id;
    let od = mlp.config.output;
    let gl = mlp.grad_len();
    let body = |c: usize, (ws, g, dout): &mut (Workspace, Vec<f32>, Vec<f32>), dchunk: Option<&mut [f32]>| {
        let r0 = c * CHUNK;
        let rows = CHUNK.min(n - r0);
        let xin = &input[r0 * id..(r0 + rows) * id];
        mlp.forward(w, xin, rows, ws);
        dout.resize(rows * od, 1.0);
        mlp.backward(w, xin, &dout[..rows * od], ws, g, dchunk);
    };
    let init = || (Workspace::default(), vec![0.0f32; gl], Vec::new());
    let reduce = |mut a: Vec<f32>, b: Vec<f32>| {
        add_assign(&mut a, &b);
        a
    };
    match d_in {
        Some(d) => d
            .par_chunks_mut(CHUNK * id)
            .enumerate()
            .fold(init, |mut s, (c, dc)| {
                body(c, &mut s, Some(dc));
                s
            })
            .map(|s| s.1)
            .reduce(|| vec![0.0; gl], reduce),
        None => (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .fold(init, |mut s, c| {
                body(c, &mut s, None);
                s
            })
            .map(|s| s.1)
            .reduce(|| vec![0.0; gl], reduce),
    }
}

/// The same network composed from whole-batch `gemm` calls (each layer: one product for
/// the forward, two for the backward, intermediate activations in full-size buffers).
pub fn composed_mlp_pass(mlp: &Mlp, w: &[f32], input: &[f32], threads: usize) -> Vec<f32> {
    let par = if threads > 1 { gemm::Parallelism::Rayon(threads) } else { gemm::Parallelism::None };
    let dims = mlp.layer_dims();
    let n = input.len() / mlp.config.input;
    let act = mlp.config.activation;
    let mut acts: Vec<Vec<f32>> = vec![input.to_vec()];
    let mut offs = Vec::new();
    let mut o = 0;
    for &(i, out) in &dims {
        offs.push((o, o + i * out));
        o += i * out + out;
    }
    assert!(mlp.config.skips.is_empty(), "the composed reference has no skip connections");
    for (li, &(i, out)) in dims.iter().enumerate() {
        let mut y = vec![0.0f32; n * out];
        matmul(
            n,
            out,
            i,
            &mut y,
            View::rows(out),
            false,
            &acts[li],
            View::rows(i),
            &w[offs[li].0..],
            View::transposed(i),
            par,
        );
        let b = &w[offs[li].1..offs[li].1 + out];
        let last = li + 1 == dims.len();
        // Elementwise work uses the same vectorised kernels as the fused pass, so the ratio
        // measures the fusion (cache residency, no full-size intermediates), not the kernels.
        y.par_chunks_mut(out * CHUNK).for_each(|rows| {
            for row in rows.chunks_exact_mut(out) {
                for (v, bb) in row.iter_mut().zip(b) {
                    *v += bb;
                }
            }
            if !last {
                crate::simd::apply(act, rows);
            }
        });
        acts.push(y);
    }
    let mut grad = vec![0.0f32; mlp.grad_len()];
    let mut delta = vec![1.0f32; n * dims.last().map(|d| d.1).unwrap_or(0)];
    for li in (0..dims.len()).rev() {
        let (i, out) = dims[li];
        matmul(
            out,
            i,
            n,
            &mut grad[offs[li].0..],
            View::rows(i),
            true,
            &delta,
            View::transposed(out),
            &acts[li],
            View::rows(i),
            par,
        );
        let gb: Vec<f32> = delta
            .par_chunks(out)
            .fold(
                || vec![0.0f32; out],
                |mut s, r| {
                    add_assign(&mut s, r);
                    s
                },
            )
            .reduce(
                || vec![0.0f32; out],
                |mut a, b| {
                    add_assign(&mut a, &b);
                    a
                },
            );
        add_assign(&mut grad[offs[li].1..offs[li].1 + out], &gb);
        let mut dx = vec![0.0f32; n * i];
        matmul(n, i, out, &mut dx, View::rows(i), false, &delta, View::rows(out), &w[offs[li].0..], View::rows(i), par);
        if li > 0 {
            let h = &acts[li];
            dx.par_chunks_mut(i * CHUNK)
                .zip(h.par_chunks(i * CHUNK))
                .for_each(|(d, y)| crate::simd::backward(act, y, d));
        }
        delta = dx;
    }
    grad
}

fn layer_rates(shapes: &[(usize, usize)], rows: usize, threads: usize) -> Vec<LayerRate> {
    let par = if threads > 1 { gemm::Parallelism::Rayon(threads) } else { gemm::Parallelism::None };
    let mut r = Rng::new(7);
    shapes
        .iter()
        .map(|&(i, o)| {
            let x: Vec<f32> = (0..rows * i).map(|_| r.range(-1.0, 1.0)).collect();
            let w: Vec<f32> = (0..i * o).map(|_| r.range(-1.0, 1.0)).collect();
            let mut y = vec![0.0f32; rows * o];
            let flops = 2.0 * rows as f64 * i as f64 * o as f64;
            let t_gemm = median_time(5, || {
                matmul(rows, o, i, &mut y, View::rows(o), false, &x, View::rows(i), &w, View::transposed(i), par)
            });
            let t_chunk = median_time(5, || {
                y.par_chunks_mut(CHUNK * o).zip(x.par_chunks(CHUNK * i)).for_each(|(yc, xc)| {
                    let m = xc.len() / i;
                    matmul(
                        m,
                        o,
                        i,
                        yc,
                        View::rows(o),
                        false,
                        xc,
                        View::rows(i),
                        &w,
                        View::transposed(i),
                        gemm::Parallelism::None,
                    )
                })
            });
            LayerRate {
                shape: format!("{i}→{o}"),
                rows,
                gemm_gflops: flops / t_gemm / 1e9,
                chunked_gflops: flops / t_chunk / 1e9,
            }
        })
        .collect()
}

/// Runs every measurement with `threads` threads. `scale` shrinks the batches (1.0 = full).
pub fn run(threads: usize, scale: f64) -> ThreadResult {
    let pool = crate::parallel::pool(threads);
    pool.install(|| run_inner(threads, scale))
}

/// The figures of the default SDF field (hash grid + MLP): its forward and backward, the
/// fused MLP against plain `gemm` calls, the hash grid against a pure gather.
struct FieldFigures {
    mlp: Mlp,
    grid: HashGridConfig,
    samples: usize,
    t_field: f64,
    mlp_ratio: f64,
    t_gather: f64,
    t_hash_fwd: f64,
    hash_ratio: f64,
}

fn field_figures(threads: usize, sized: &impl Fn(usize) -> usize) -> FieldFigures {
    let gcfg = HashGridConfig::default();
    let grid = HashGrid::new(gcfg, 1);
    let mlp = Mlp::new(default_sdf_mlp(grid.output_dim()), 2);
    let w = mlp.effective_weights();
    let n = sized(1 << 18);
    let x = ray_samples(n, 128, 3);
    let ge = grid.output_dim();
    let mut enc = vec![0.0f32; n * ge];
    let mut input = vec![0.0f32; n * mlp.config.input];
    let mut d_input = vec![0.0f32; n * mlp.config.input];
    let mut d_enc = vec![0.0f32; n * ge];
    let mut grid_grad = crate::alloc::zeroed_vec(grid.params.len());
    let t_field = median_time(5, || {
        grid.forward_parallel(&x, &mut enc);
        input.par_chunks_mut(mlp.config.input).zip(enc.par_chunks(ge)).zip(x.par_chunks(3)).for_each(
            |((row, e), p)| {
                for k in 0..3 {
                    row[k] = p[k] * 2.0 - 1.0;
                }
                row[3..].copy_from_slice(e);
            },
        );
        let _g = fused_mlp_pass(&mlp, &w, &input, Some(&mut d_input));
        d_enc
            .par_chunks_mut(ge)
            .zip(d_input.par_chunks(mlp.config.input))
            .for_each(|(d, s)| d.copy_from_slice(&s[3..]));
        grid_grad.par_chunks_mut(1 << 16).for_each(|c| c.fill(0.0));
        grid.backward_levels(&x, &d_enc, &mut grid_grad);
    });
    let (_, _, mlp_ratio) = paired_times(
        7,
        || {
            let _ = fused_mlp_pass(&mlp, &w, &input, None);
        },
        || {
            let _ = composed_mlp_pass(&mlp, &w, &input, threads);
        },
    );
    let mut sink = 0.0;
    let (t_gather, t_hash_fwd, hash_ratio) =
        paired_times(7, || sink += grid.gather_only(&x), || grid.forward_parallel(&x, &mut enc));
    std::hint::black_box(sink);

    FieldFigures { mlp, grid: gcfg, samples: n, t_field, mlp_ratio, t_gather, t_hash_fwd, hash_ratio }
}

/// The figures of the NeuS SDF MLP (6 frequencies, 8×256 with a skip): its time and the
/// same widths as a plain chain against plain `gemm` calls.
struct NeusFigures {
    plain: Mlp,
    samples: usize,
    t_neus: f64,
    neus_ratio: f64,
}

fn neus_figures(threads: usize, sized: &impl Fn(usize) -> usize) -> NeusFigures {
    let fe = Frequency::new(3, 6);
    let neus = Mlp::new(MlpConfig::neus_sdf(fe.output_dim(), 256), 4);
    let nw = neus.effective_weights();
    let nn = sized(1 << 14);
    let nx: Vec<f32> = ray_samples(nn, 64, 5).iter().map(|v| v * 2.0 - 1.0).collect();
    let mut ne = vec![0.0f32; nn * fe.output_dim()];
    let mut dne = vec![0.0f32; nn * fe.output_dim()];
    let mut dnx = vec![0.0f32; nn * 3];
    let t_neus = median_time(3, || {
        ne.par_chunks_mut(CHUNK * fe.output_dim()).zip(nx.par_chunks(CHUNK * 3)).for_each(|(o, i)| fe.forward(i, o));
        let _g = fused_mlp_pass(&neus, &nw, &ne, Some(&mut dne));
        dnx.par_chunks_mut(CHUNK * 3)
            .zip(dne.par_chunks(CHUNK * fe.output_dim()))
            .zip(nx.par_chunks(CHUNK * 3))
            .for_each(|((d, g), i)| {
                let mut none = [];
                fe.backward(i, g, &mut none, Some(d));
            });
    });
    // Reference without the skip: the same widths as a plain chain (the skip changes no FLOPs).
    let mut plain = MlpConfig::neus_sdf(fe.output_dim(), 256);
    plain.skips.clear();
    plain.weight_norm = false;
    let neus_plain = Mlp::new(plain, 4);
    let pw = neus_plain.effective_weights();
    let (_, _, neus_ratio) = paired_times(
        5,
        || {
            let _ = fused_mlp_pass(&neus_plain, &pw, &ne, None);
        },
        || {
            let _ = composed_mlp_pass(&neus_plain, &pw, &ne, threads);
        },
    );

    NeusFigures { plain: neus_plain, samples: nn, t_neus, neus_ratio }
}

/// The TensoRF VM lookups (density 16 components, appearance 48), alone and with the
/// appearance basis (144 → 27): (samples, seconds, seconds with the basis).
fn tensorf_figures(sized: &impl Fn(usize) -> usize) -> (usize, f64, f64) {
    let res = [128, 128, 128];
    let dens = TensorfVm::new(res, 16, 0.1, 6);
    let app = TensorfVm::new(res, 48, 0.1, 7);
    let mut rb = Rng::new(8);
    let basis: Vec<f32> = (0..144 * 27).map(|_| rb.range(-0.1, 0.1)).collect();
    let tn = sized(1 << 18);
    let tx = ray_samples(tn, 128, 9);
    let mut dfeat = vec![0.0f32; tn * 48];
    let mut afeat = vec![0.0f32; tn * 144];
    let mut d_dens = vec![0.0f32; dens.params.len()];
    let mut d_app = vec![0.0f32; app.params.len()];
    let ones_d = vec![1.0f32; tn * 48];
    let ones_a = vec![1.0f32; tn * 144];
    // Lookup only: density and appearance features, forward and parameter backward.
    let t_tensorf = median_time(5, || {
        dens.forward_parallel(&tx, &mut dfeat);
        app.forward_parallel(&tx, &mut afeat);
        d_dens.fill(0.0);
        d_app.fill(0.0);
        TensorfVm::backward_modes_many(&mut [(&dens, &tx, &ones_d, &mut d_dens), (&app, &tx, &ones_a, &mut d_app)]);
    });
    // With the appearance basis (144 → 27) as chunked products, forward and backward.
    let mut d_afeat = vec![0.0f32; tn * 144];
    let t_tensorf_basis = median_time(5, || {
        dens.forward_parallel(&tx, &mut dfeat);
        app.forward_parallel(&tx, &mut afeat);
        let _d_basis = d_afeat
            .par_chunks_mut(CHUNK * 144)
            .zip(afeat.par_chunks(CHUNK * 144))
            .fold(
                || (vec![0.0f32; 27 * 144], vec![0.0f32; CHUNK * 27], vec![1.0f32; CHUNK * 27]),
                |(mut gb, mut feat, dfe), (da, a)| {
                    let m = a.len() / 144;
                    matmul(
                        m,
                        27,
                        144,
                        &mut feat,
                        View::rows(27),
                        false,
                        a,
                        View::rows(144),
                        &basis,
                        View::transposed(144),
                        gemm::Parallelism::None,
                    );
                    matmul(
                        27,
                        144,
                        m,
                        &mut gb,
                        View::rows(144),
                        true,
                        &dfe,
                        View::transposed(27),
                        a,
                        View::rows(144),
                        gemm::Parallelism::None,
                    );
                    matmul(
                        m,
                        144,
                        27,
                        da,
                        View::rows(144),
                        false,
                        &dfe,
                        View::rows(27),
                        &basis,
                        View::rows(144),
                        gemm::Parallelism::None,
                    );
                    (gb, feat, dfe)
                },
            )
            .map(|s| s.0)
            .reduce(
                || vec![0.0f32; 27 * 144],
                |mut a, b| {
                    add_assign(&mut a, &b);
                    a
                },
            );
        d_dens.fill(0.0);
        d_app.fill(0.0);
        TensorfVm::backward_modes_many(&mut [(&dens, &tx, &ones_d, &mut d_dens), (&app, &tx, &d_afeat, &mut d_app)]);
    });

    (tn, t_tensorf, t_tensorf_basis)
}

fn run_inner(threads: usize, scale: f64) -> ThreadResult {
    let sized = |n: usize| ((n as f64 * scale) as usize).max(CHUNK * 4);
    let FieldFigures { mlp, grid: gcfg, samples: n, t_field, mlp_ratio, t_gather, t_hash_fwd, hash_ratio } =
        field_figures(threads, &sized);
    let NeusFigures { plain: neus_plain, samples: nn, t_neus, neus_ratio } = neus_figures(threads, &sized);
    let (tn, t_tensorf, t_tensorf_basis) = tensorf_figures(&sized);
    let mut shapes: Vec<(usize, usize)> = mlp.layer_dims();
    for s in neus_plain.layer_dims() {
        if !shapes.contains(&s) {
            shapes.push(s);
        }
    }
    let layers = layer_rates(&shapes, sized(1 << 16), threads);
    // gemm rate for the NeuS network: FLOP-weighted over its layer shapes.
    let neus_dims = neus_plain.layer_dims();
    let gemm_time_per_point: f64 = neus_dims
        .iter()
        .map(|&(i, o)| {
            let rate = layers.iter().find(|l| l.shape == format!("{i}→{o}")).map(|l| l.gemm_gflops).unwrap_or(1.0);
            3.0 * 2.0 * (i * o) as f64 / (rate * 1e9)
        })
        .sum();
    let neus_rate = nn as f64 / t_neus;
    ThreadResult {
        threads,
        avx512: crate::linalg::has_avx512(),
        sdf_field_samples_per_s: n as f64 / t_field,
        sdf_field_config: format!(
            "hash grid {}×{} 2^{} {}→{} + MLP {:?} softplus(100)",
            gcfg.levels,
            gcfg.features,
            gcfg.log2_table_size,
            gcfg.base_res,
            gcfg.max_res,
            mlp.layer_dims()
        ),
        neus_mlp_samples_per_s: neus_rate,
        neus_mlp_flop_efficiency: gemm_time_per_point * neus_rate,
        tensorf_samples_per_s: tn as f64 / t_tensorf,
        tensorf_with_basis_samples_per_s: tn as f64 / t_tensorf_basis,
        mlp_vs_gemm_ratio: mlp_ratio,
        neus_mlp_vs_gemm_ratio: neus_ratio,
        hashgrid_forward_samples_per_s: n as f64 / t_hash_fwd,
        gather_samples_per_s: n as f64 / t_gather,
        hashgrid_vs_gather_ratio: 1.0 / hash_ratio,
        layers,
    }
}

impl std::fmt::Display for ThreadResult {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        writeln!(f, "threads {} (AVX-512: {})", self.threads, if self.avx512 { "yes" } else { "no" })?;
        writeln!(
            f,
            "  default SDF field fwd+bwd   {:>12.0} samples/s   [{}]",
            self.sdf_field_samples_per_s, self.sdf_field_config
        )?;
        writeln!(
            f,
            "  NeuS SDF MLP fwd+bwd        {:>12.0} samples/s   ({:.2} of its FLOPs at the plain-gemm rate)",
            self.neus_mlp_samples_per_s, self.neus_mlp_flop_efficiency
        )?;
        writeln!(
            f,
            "  TensoRF VM dens+app fwd+bwd {:>12.0} samples/s   ({:.0} with the 144→27 basis)",
            self.tensorf_samples_per_s, self.tensorf_with_basis_samples_per_s
        )?;
        writeln!(
            f,
            "  fused MLP vs composed gemm  {:>12.2}× (default field MLP), {:.2}× (NeuS widths)",
            self.mlp_vs_gemm_ratio, self.neus_mlp_vs_gemm_ratio
        )?;
        writeln!(
            f,
            "  hash grid fwd / pure gather {:>12.2}  ({:.0} vs {:.0} samples/s)",
            self.hashgrid_vs_gather_ratio, self.hashgrid_forward_samples_per_s, self.gather_samples_per_s
        )?;
        writeln!(f, "  dense layers (GFLOP/s):      shape        rows   one gemm   fused chunks")?;
        for l in &self.layers {
            writeln!(
                f,
                "                               {:<10} {:>6} {:>10.1} {:>12.1}",
                l.shape, l.rows, l.gemm_gflops, l.chunked_gflops
            )?;
        }
        Ok(())
    }
}
