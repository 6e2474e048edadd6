#version 450
// adam: one AdamW step over a flat parameter range, then the gradient is zeroed for the next
// accumulation. Reads the per-step decisions of optim_schedule (lr, clip scale, bias
// corrections, skip). Parameters from `split` on (the medium block, last in the layout) step
// with lr * tail_lr_scale: the fog has a handful of parameters that every ray sees, the field
// millions that few rays see, and one rate does not suit both. The factor is the host
// schedule's where it gives one (words 13-14 of the state: the host learns only with the
// frames whether they carry measured depth), else the push constant's. On a skipped step only
// the gradient is cleared: parameters and moments stay untouched, so a non-finite gradient can
// never poison them.
//   g = grad * scale;  m = b1 m + (1-b1) g;  v = b2 v + (1-b2) g^2
//   p -= lr_i * ( (m / bc1) / (sqrt(v / bc2) + eps) + wd * p )    (decoupled weight decay)
//   lr_i = lr * (i >= split ? tail_lr_scale : 1)
//   tail_lr_scale = sched_on != 0 && sched_tail_lr_scale > 0 ? sched_tail_lr_scale : push's
//
// Dispatch: one invocation per parameter, ceil(n / WG) workgroups.
// Bindings: 0 params, 1 grads, 2 adam_m, 3 adam_v (all read-write), 4 state (read, with the
// host's schedule after it: optim_schedule.comp gives the layout).
// Specialization: 0 WG. Push: n, beta1, beta2, eps, weight_decay, split, tail_lr_scale.
layout(constant_id = 0) const int WG = 64;
layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) buffer Params { float params[]; };
layout(std430, set = 0, binding = 1) buffer Grads { float grads[]; };
layout(std430, set = 0, binding = 2) buffer M { float adam_m[]; };
layout(std430, set = 0, binding = 3) buffer V { float adam_v[]; };
layout(std430, set = 0, binding = 4) readonly buffer State {
    uint step;
    uint skipped;
    float grad_norm;
    float lr;
    float scale;
    uint skip_now;
    float bc1;
    float bc2;
    float sum1;
    float sum2;
    uint sched_base;
    float sched_p0;
    float sched_dp;
    uint sched_on;
    float sched_tail_lr_scale;
} st;

layout(push_constant) uniform Push {
    uint n;
    float beta1;
    float beta2;
    float eps;
    float weight_decay;
    uint split;
    float tail_lr_scale;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.n) return;
    if (st.skip_now != 0u) {
        grads[i] = 0.0;
        return;
    }
    float g = grads[i] * st.scale;
    float m = pc.beta1 * adam_m[i] + (1.0 - pc.beta1) * g;
    float v = pc.beta2 * adam_v[i] + (1.0 - pc.beta2) * g * g;
    adam_m[i] = m;
    adam_v[i] = v;
    float p = params[i];
    float tail = st.sched_on != 0u && st.sched_tail_lr_scale > 0.0 ? st.sched_tail_lr_scale : pc.tail_lr_scale;
    float lr = i >= pc.split ? st.lr * tail : st.lr;
    params[i] = p - lr * ((m / st.bc1) / (sqrt(v / st.bc2) + pc.eps) + pc.weight_decay * p);
    grads[i] = 0.0;
}
