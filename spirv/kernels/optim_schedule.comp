#version 450
// optim_schedule: second pass of the gradient norm and the per-step optimiser decisions, on the
// GPU so that many steps can run in one submit with no host round trip.
//   norm  = sqrt(sum of partial sums);  skip the step if any gradient was non-finite
//   scale = max_norm > 0 ? min(1, max_norm / norm) : 1           (global-norm clipping)
//   t     = number of applied steps including this one (skipped steps do not advance t)
//   lr    = lr0 * (lr_final / lr0)^progress * min(1, t / warmup)
//   progress = min(t-1, decay_steps) / decay_steps, or where the host wrote a schedule (a fit's
//              budget: its steps are known only as they run, so the host re-plans between
//              submits) clamp(p0 + (t-1-base) * dp, 0, 1)
//   bc    = 1 - beta^t                                              (Adam bias corrections)
// 1 - beta^t cancels catastrophically in f32 for beta2 = 0.999 (and pow() is approximate on
// some drivers), so it is computed as (1 - beta) * S_t with S_t = 1 + beta * S_{t-1}, a sum of
// positive terms: (1 - beta) is exact in f32 (Sterbenz) and S_t has relative error ~t*2^-24.
// State layout (uint/float words): 0 step, 1 skipped, 2 grad_norm, 3 lr, 4 scale, 5 skip_now,
// 6 bc1, 7 bc2, 8 sum1, 9 sum2; then the host's schedule, read only: 10 base, 11 p0, 12 dp,
// 13 on (0: the push constants' decay_steps), 14 the tail's learning-rate factor (adam's)
// (mirrored by engine/src/kernels/optim_schedule.rs).
//
// Dispatch: exactly one workgroup. Bindings: 0 partials (read), 1 state (read-write).
// Specialization: 0 WG. Push: groups, lr0, lr_final, decay_steps, warmup_steps, max_norm,
// beta1, beta2.
layout(constant_id = 0) const int WG = 64;
layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) readonly buffer Partials { float partials[]; };
layout(std430, set = 0, binding = 1) buffer State {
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
    uint groups;
    float lr0;
    float lr_final;
    uint decay_steps;
    uint warmup_steps;
    float max_norm;
    float beta1;
    float beta2;
} pc;

shared float s_sum[WG];
shared float s_bad[WG];

void main() {
    uint lid = gl_LocalInvocationID.x;
    float sum = 0.0;
    float bad = 0.0;
    for (uint g = lid; g < pc.groups; g += uint(WG)) {
        sum += partials[2u * g];
        bad += partials[2u * g + 1u];
    }
    s_sum[lid] = sum;
    s_bad[lid] = bad;
    barrier();
    for (uint h = uint(WG) / 2u; h > 0u; h >>= 1u) {
        if (lid < h) {
            s_sum[lid] += s_sum[lid + h];
            s_bad[lid] += s_bad[lid + h];
        }
        barrier();
    }
    if (lid != 0u) return;

    float norm = sqrt(s_sum[0]);
    st.grad_norm = norm;
    if (s_bad[0] > 0.0) {
        st.skip_now = 1u;
        st.skipped += 1u;
        return;
    }
    st.skip_now = 0u;
    uint t = st.step + 1u;
    st.step = t;
    float scale = 1.0;
    if (pc.max_norm > 0.0 && norm > pc.max_norm) scale = pc.max_norm / norm;
    st.scale = scale;
    float progress = pc.decay_steps > 0u ? float(min(t - 1u, pc.decay_steps)) / float(pc.decay_steps) : 0.0;
    if (st.sched_on != 0u) progress = clamp(st.sched_p0 + float(t - 1u - st.sched_base) * st.sched_dp, 0.0, 1.0);
    float lr = pc.lr0 * pow(pc.lr_final / pc.lr0, progress);
    if (pc.warmup_steps > 0u) lr *= min(1.0, float(t) / float(pc.warmup_steps));
    st.lr = lr;
    st.sum1 = 1.0 + pc.beta1 * st.sum1;
    st.sum2 = 1.0 + pc.beta2 * st.sum2;
    st.bc1 = (1.0 - pc.beta1) * st.sum1;
    st.bc2 = (1.0 - pc.beta2) * st.sum2;
}
