//! f64 reference of the MLP forward and backward passes, on the same parameter layout as
//! the GPU (`MlpLayout`), so one parameter vector serves both.

use crate::model::{Activation, MlpLayout};

/// `act(z)`.
pub fn activate(act: Activation, z: f64) -> f64 {
    match act {
        Activation::None => z,
        Activation::Relu => z.max(0.0),
        Activation::Sigmoid => 1.0 / (1.0 + (-z).exp()),
        Activation::Exp => z.exp(),
        Activation::Softplus => z.max(0.0) + (-z.abs()).exp().ln_1p(),
    }
}

/// `d act / dz` expressed through the output `y = act(z)` (what the kernels store).
pub fn activate_grad_from_output(act: Activation, y: f64) -> f64 {
    match act {
        Activation::None => 1.0,
        Activation::Relu => {
            if y > 0.0 {
                1.0
            } else {
                0.0
            }
        }
        Activation::Sigmoid => y * (1.0 - y),
        Activation::Exp => y,
        Activation::Softplus => 1.0 - (-y).exp(),
    }
}

/// Every layer's output for `rows` rows of padded input `x` (`rows x n_in_padded`):
/// `out[l]` is `rows x layers[l].n_out`. `y_l = act_l(W_l y_{l-1} + b_l)`.
pub fn forward(layout: &MlpLayout, params: &[f64], x: &[f64], rows: usize) -> Vec<Vec<f64>> {
    forward_with_pre_activations(layout, params, x, rows).0
}

/// [`forward`], also returning every layer's pre-activation `z_l = W_l y_{l-1} + b_l` (tests
/// use it to keep away from ReLU kinks, where f32 and f64 may legitimately disagree).
pub fn forward_with_pre_activations(
    layout: &MlpLayout,
    params: &[f64],
    x: &[f64],
    rows: usize,
) -> (Vec<Vec<f64>>, Vec<Vec<f64>>) {
    let mut outs: Vec<Vec<f64>> = Vec::with_capacity(layout.layers.len());
    let mut pres: Vec<Vec<f64>> = Vec::with_capacity(layout.layers.len());
    for (li, l) in layout.layers.iter().enumerate() {
        let (n_in, n_out) = (l.n_in as usize, l.n_out as usize);
        let input: &[f64] = if li == 0 { x } else { &outs[li - 1] };
        let w = &params[l.weight_offset as usize..];
        let b = &params[l.bias_offset as usize..];
        let mut y = vec![0.0; rows * n_out];
        let mut pre = vec![0.0; rows * n_out];
        for r in 0..rows {
            let xi = &input[r * n_in..(r + 1) * n_in];
            for j in 0..n_out {
                let z: f64 = (0..n_in).map(|i| w[j * n_in + i] * xi[i]).sum::<f64>() + b[j];
                pre[r * n_out + j] = z;
                y[r * n_out + j] = activate(l.act, z);
            }
        }
        outs.push(y);
        pres.push(pre);
    }
    (outs, pres)
}

/// Gradients of `sum(dy * y_out)`: returns `(dparams, dx)` with `dparams` in the layout's
/// flat indexing (`param_floats` long) and `dx` as `rows x n_in_padded`.
/// Per layer, from the top: `dz = dy * act'(y)`, `dW = dz^T x`, `db = sum_r dz`, `dx = W^T dz`.
pub fn backward(
    layout: &MlpLayout,
    params: &[f64],
    x: &[f64],
    acts: &[Vec<f64>],
    dy: &[f64],
    rows: usize,
) -> (Vec<f64>, Vec<f64>) {
    let mut dparams = vec![0.0; layout.param_floats as usize];
    let mut g = dy.to_vec();
    for (li, l) in layout.layers.iter().enumerate().rev() {
        let (n_in, n_out) = (l.n_in as usize, l.n_out as usize);
        let input: &[f64] = if li == 0 { x } else { &acts[li - 1] };
        let y = &acts[li];
        let dz: Vec<f64> = (0..rows * n_out).map(|k| g[k] * activate_grad_from_output(l.act, y[k])).collect();
        let (wo, bo) = (l.weight_offset as usize, l.bias_offset as usize);
        let mut dx = vec![0.0; rows * n_in];
        for r in 0..rows {
            for j in 0..n_out {
                let d = dz[r * n_out + j];
                dparams[bo + j] += d;
                for i in 0..n_in {
                    dparams[wo + j * n_in + i] += d * input[r * n_in + i];
                    dx[r * n_in + i] += params[wo + j * n_in + i] * d;
                }
            }
        }
        g = dx;
    }
    (dparams, g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::MlpShape;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
    }

    #[test]
    fn worked_example_by_hand() {
        // 1 input -> 16 hidden (only unit 0 non-zero) -> 1 output, identity output.
        let s = MlpShape { n_in: 1, width: 16, hidden: 1, n_out: 1, output: Activation::None };
        let l = s.layout().unwrap();
        let mut p = vec![0.0; l.param_floats as usize];
        p[l.layers[0].weight_offset as usize] = 2.0; // W0[0][0]
        p[l.layers[0].bias_offset as usize] = -1.0; // b0[0]
        p[l.layers[1].weight_offset as usize] = 3.0; // W1[0][0]
        p[l.layers[1].bias_offset as usize] = 0.5; // b1[0]
        let x = [1.5, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0];
        let acts = forward(&l, &p, &x, 2);
        // row 0: relu(2*1.5 - 1) = 2 -> 3*2 + 0.5 = 6.5; row 1: relu(0.5 - 1) = 0 -> 0.5
        assert_eq!(acts[1][0], 6.5);
        assert_eq!(acts[1][4], 0.5);
        let mut dy = vec![0.0; 8];
        dy[0] = 1.0;
        dy[4] = 1.0;
        let (dp, dx) = backward(&l, &p, &x, &acts, &dy, 2);
        assert_eq!(dp[l.layers[1].weight_offset as usize], 2.0); // sum of hidden unit 0 outputs
        assert_eq!(dp[l.layers[1].bias_offset as usize], 2.0);
        assert_eq!(dp[l.layers[0].weight_offset as usize], 3.0 * 1.5); // only row 0 is active
        assert_eq!(dx[0], 3.0 * 2.0);
        assert_eq!(dx[4], 0.0);
    }

    #[test]
    fn gradients_match_central_differences() {
        for output in [Activation::None, Activation::Sigmoid, Activation::Exp, Activation::Softplus] {
            let s = MlpShape { n_in: 5, width: 16, hidden: 2, n_out: 3, output };
            let l = s.layout().unwrap();
            let mut seed = 7u64;
            let mut p: Vec<f64> =
                (0..l.param_floats).map(|i| if l.is_padding(i) { 0.0 } else { 0.5 * lcg(&mut seed) }).collect();
            let rows = 3;
            let n_in = s.in_padded() as usize;
            let x: Vec<f64> = (0..rows * n_in).map(|k| if k % n_in < 5 { lcg(&mut seed) } else { 0.0 }).collect();
            let n_out = s.out_padded() as usize;
            let dy: Vec<f64> = (0..rows * n_out).map(|k| if k % n_out < 3 { lcg(&mut seed) } else { 0.0 }).collect();
            let loss = |p: &[f64], x: &[f64]| -> f64 {
                let a = forward(&l, p, x, rows);
                a.last().unwrap().iter().zip(&dy).map(|(y, d)| y * d).sum()
            };
            let acts = forward(&l, &p, &x, rows);
            let (dp, dx) = backward(&l, &p, &x, &acts, &dy, rows);
            let h = 1e-6;
            for i in 0..p.len() {
                let orig = p[i];
                p[i] = orig + h;
                let up = loss(&p, &x);
                p[i] = orig - h;
                let down = loss(&p, &x);
                p[i] = orig;
                let fd = (up - down) / (2.0 * h);
                assert!(
                    (fd - dp[i]).abs() <= 1e-6 * (1.0 + fd.abs()),
                    "{output:?} param {i}: fd {fd} vs analytic {}",
                    dp[i]
                );
            }
            let mut xm = x.clone();
            for k in 0..x.len() {
                let orig = xm[k];
                xm[k] = orig + h;
                let up = loss(&p, &xm);
                xm[k] = orig - h;
                let down = loss(&p, &xm);
                xm[k] = orig;
                let fd = (up - down) / (2.0 * h);
                assert!(
                    (fd - dx[k]).abs() <= 1e-6 * (1.0 + fd.abs()),
                    "{output:?} input {k}: fd {fd} vs analytic {}",
                    dx[k]
                );
            }
        }
    }
}
