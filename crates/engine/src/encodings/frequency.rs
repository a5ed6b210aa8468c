//! Frequency (positional) encoding as NeRF/NeuS use it: the input followed by
//! sin(2^k x) and cos(2^k x) for k = 0 … L−1 (NeuS's log-sampled bands, no π factor).
//! Output order per point: [x, sin(x), cos(x), sin(2x), cos(2x), …], each block `input_dim` wide.

use super::Encoding;

#[derive(Debug, Clone)]
pub struct Frequency {
    pub input_dim: usize,
    pub frequencies: usize,
    /// Whether the raw input is included first (NeuS: yes).
    pub include_input: bool,
}

impl Frequency {
    pub fn new(input_dim: usize, frequencies: usize) -> Self {
        Frequency { input_dim, frequencies, include_input: true }
    }
}

impl Encoding for Frequency {
    fn input_dim(&self) -> usize {
        self.input_dim
    }

    fn output_dim(&self) -> usize {
        self.input_dim * (self.include_input as usize + 2 * self.frequencies)
    }

    fn params(&self) -> &[f32] {
        &[]
    }

    fn params_mut(&mut self) -> &mut [f32] {
        &mut []
    }

    fn forward(&self, x: &[f32], out: &mut [f32]) {
        let (d, od) = (self.input_dim, self.output_dim());
        for (xi, oi) in x.chunks_exact(d).zip(out.chunks_exact_mut(od)) {
            let mut o = 0;
            if self.include_input {
                oi[..d].copy_from_slice(xi);
                o = d;
            }
            let mut f = 1.0f32;
            for _ in 0..self.frequencies {
                for k in 0..d {
                    let (s, c) = (xi[k] * f).sin_cos();
                    oi[o + k] = s;
                    oi[o + d + k] = c;
                }
                o += 2 * d;
                f *= 2.0;
            }
        }
    }

    fn backward(&self, x: &[f32], d_out: &[f32], _d_params: &mut [f32], d_x: Option<&mut [f32]>) {
        let Some(d_x) = d_x else { return };
        let (d, od) = (self.input_dim, self.output_dim());
        for ((xi, gi), dxi) in x.chunks_exact(d).zip(d_out.chunks_exact(od)).zip(d_x.chunks_exact_mut(d)) {
            let mut o = 0;
            for k in 0..d {
                dxi[k] = if self.include_input { gi[k] } else { 0.0 };
            }
            if self.include_input {
                o = d;
            }
            let mut f = 1.0f32;
            for _ in 0..self.frequencies {
                for k in 0..d {
                    // d sin(f x) = f cos(f x), d cos(f x) = −f sin(f x)
                    let (s, c) = (xi[k] * f).sin_cos();
                    dxi[k] += f * (c * gi[o + k] - s * gi[o + d + k]);
                }
                o += 2 * d;
                f *= 2.0;
            }
        }
    }
}
