//! f64 reference of one optimiser step: global-norm clipping, skip on non-finite gradients,
//! the learning-rate schedule, and AdamW with bias correction (mirrors `optim_schedule.comp`
//! and `adam.comp`).

use crate::kernels::optim_schedule::{paced_progress, Schedule};
use crate::network::{AdamConfig, LrTail};

/// Optimiser state of the reference.
#[derive(Debug, Clone, Default)]
pub struct AdamState {
    /// Applied steps.
    pub step: u32,
    /// Skipped steps.
    pub skipped: u32,
    /// First moments.
    pub m: Vec<f64>,
    /// Second moments.
    pub v: Vec<f64>,
    /// The host's schedule, where one is written (else `decay_steps`).
    pub schedule: Option<Schedule>,
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    /// The step was skipped (a gradient was not finite).
    pub skipped: bool,
    /// Global norm of the finite gradients.
    pub grad_norm: f64,
    /// Learning rate used.
    pub lr: f64,
    /// Clip scale applied to the gradients.
    pub scale: f64,
}

/// `lr(t) = lr0 (lr_final/lr0)^(min(t-1, T)/T) * min(1, t/warmup)` for applied step t >= 1.
pub fn learning_rate(cfg: &AdamConfig, t: u32) -> f64 {
    scheduled_learning_rate(cfg, None, t)
}

/// [`learning_rate`] with the decay progress of a host's `schedule` where one is given:
/// `clamp(p0 + (t - 1 - base) dp, 0, 1)` for `(t-1)/T`.
pub fn scheduled_learning_rate(cfg: &AdamConfig, schedule: Option<&Schedule>, t: u32) -> f64 {
    let (lr0, lr1) = (f64::from(cfg.lr), f64::from(cfg.lr_final));
    let progress = match schedule {
        Some(s) => (f64::from(s.p0) + f64::from(t - 1 - s.base) * f64::from(s.dp)).clamp(0.0, 1.0),
        None => paced_progress(t, cfg.decay_steps),
    };
    let mut lr = lr0 * (lr1 / lr0).powf(progress);
    if cfg.warmup_steps > 0 {
        lr *= (f64::from(t) / f64::from(cfg.warmup_steps)).min(1.0);
    }
    lr
}

/// One step on `params` with `grads`, every parameter at the schedule's rate.
pub fn step(cfg: &AdamConfig, state: &mut AdamState, params: &mut [f64], grads: &[f64]) -> StepOutcome {
    step_with_tail(cfg, state, params, grads, LrTail::NONE)
}

/// One step on `params` with `grads`, those from `tail.first` on at `tail.scale` times the
/// rate, or the host schedule's `tail_lr_scale` where it gives one (the clipping norm is
/// still over every gradient).
pub fn step_with_tail(
    cfg: &AdamConfig,
    state: &mut AdamState,
    params: &mut [f64],
    grads: &[f64],
    tail: LrTail,
) -> StepOutcome {
    if state.m.len() != params.len() {
        state.m = vec![0.0; params.len()];
        state.v = vec![0.0; params.len()];
    }
    let finite = grads.iter().all(|g| g.is_finite());
    let grad_norm = grads.iter().filter(|g| g.is_finite()).map(|g| g * g).sum::<f64>().sqrt();
    if !finite {
        state.skipped += 1;
        return StepOutcome { skipped: true, grad_norm, lr: 0.0, scale: 0.0 };
    }
    state.step += 1;
    let t = state.step;
    let max_norm = f64::from(cfg.max_grad_norm);
    let scale = if max_norm > 0.0 && grad_norm > max_norm { max_norm / grad_norm } else { 1.0 };
    let lr = scheduled_learning_rate(cfg, state.schedule.as_ref(), t);
    let tail_scale = match state.schedule {
        Some(s) if s.on != 0 && s.tail_lr_scale > 0.0 => s.tail_lr_scale,
        _ => tail.scale,
    };
    let (b1, b2) = (f64::from(cfg.beta1), f64::from(cfg.beta2));
    let bc1 = 1.0 - b1.powi(t as i32);
    let bc2 = 1.0 - b2.powi(t as i32);
    for i in 0..params.len() {
        let g = grads[i] * scale;
        state.m[i] = b1 * state.m[i] + (1.0 - b1) * g;
        state.v[i] = b2 * state.v[i] + (1.0 - b2) * g * g;
        let update = (state.m[i] / bc1) / ((state.v[i] / bc2).sqrt() + f64::from(cfg.eps))
            + f64::from(cfg.weight_decay) * params[i];
        let lr_i = if i as u64 >= u64::from(tail.first) { lr * f64::from(tail_scale) } else { lr };
        params[i] -= lr_i * update;
    }
    StepOutcome { skipped: false, grad_norm, lr, scale }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_each_parameter_by_lr_against_its_gradient_sign() {
        // With bias correction, step 1 gives m/bc1 = g and sqrt(v/bc2) = |g|: update = lr*sign(g).
        let cfg = AdamConfig { lr: 0.1, lr_final: 0.1, weight_decay: 0.0, eps: 0.0, ..AdamConfig::default() };
        let mut st = AdamState::default();
        let mut p = vec![1.0, 1.0, 1.0];
        let out = step(&cfg, &mut st, &mut p, &[3.0, -0.5, 1e-3]);
        assert!(!out.skipped);
        // The config is f32, so lr is 0.1 to f32 precision (~1e-9 here).
        assert!((p[0] - 0.9).abs() < 1e-8 && (p[1] - 1.1).abs() < 1e-8 && (p[2] - 0.9).abs() < 1e-8, "{p:?}");
    }

    #[test]
    fn non_finite_gradient_skips_and_counts() {
        let cfg = AdamConfig::default();
        let mut st = AdamState::default();
        let mut p = vec![0.5, -0.5];
        let out = step(&cfg, &mut st, &mut p, &[f64::NAN, 1.0]);
        assert!(out.skipped);
        assert_eq!((st.step, st.skipped), (0, 1));
        assert_eq!(p, vec![0.5, -0.5]);
        assert!(st.m.iter().chain(&st.v).all(|&x| x == 0.0));
    }

    #[test]
    fn clipping_and_schedule() {
        let cfg = AdamConfig {
            lr: 1e-2,
            lr_final: 1e-4,
            decay_steps: 100,
            warmup_steps: 10,
            max_grad_norm: 1.0,
            ..AdamConfig::default()
        };
        let rel = |a: f64, b: f64| (a - b).abs() / b;
        // Rates are f32 in the config: agreement to f32 precision.
        assert!(rel(learning_rate(&cfg, 1), 1e-3) < 1e-6); // warm-up 1/10
        assert!(rel(learning_rate(&cfg, 51), 1e-3) < 1e-6); // halfway in log space
        assert!(rel(learning_rate(&cfg, 1000), 1e-4) < 1e-6);
        let mut st = AdamState::default();
        let mut p = vec![0.0; 2];
        let out = step(&cfg, &mut st, &mut p, &[3.0, 4.0]);
        assert!((out.grad_norm - 5.0).abs() < 1e-12 && (out.scale - 0.2).abs() < 1e-12);
    }
}
