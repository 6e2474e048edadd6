#version 450
// render_loss: the fused compositing of one ray and the backward pass of the five losses to
// per-sample gradients. Mirrors engine/src/reference/render.rs exactly (read its header for the
// equations); f32 throughout, with phi(sigma, delta) = (1 - e^{-sigma delta}) / sigma evaluated
// by series below x = sigma delta = 0.1 (no 0/0, no cancellation in 1 - e^{-x}).
//
// Dispatch: one invocation per ray, ceil(rays / WG) workgroups.
// Bindings (float arrays, fixed strides):
//   0 samples    (read)  per sample SAMPLE_IN floats: t, delta, sigma_c, c_c.rgb, sigma_p, c_p.rgb
//   1 rays       (read)  per ray RAY_IN floats: count, pixel.rgb, depth target (< 0: none),
//                        tail sigma_p, tail length (may be +inf), tail c_p.rgb, c_bg.rgb
//   2 sample_grads (read-write) per sample 8 floats: d sigma_c, d c_c.rgb, d sigma_p, d c_p.rgb;
//                        slots 0..2 hold T_F, T_c, T_p before the sample between the passes
//   3 ray_out    (write) per ray RAY_OUT floats: foggy.rgb, clear.rgb, depth, transmission,
//                        opacity, loss rgb, airlight, clear entropy, fog entropy, depth, total,
//                        free space
//   4 ray_grads  (write) per ray 8 floats: d tail sigma_p, d tail c_p.rgb, d c_bg.rgb, 0
//   5 scene_constants (read) the airlight prior c_p0 at floats 6..8 (after the sampler's
//                        normalisation; a buffer, so that recorded programs survive a new prior)
// Specialization: 0 WG, 1 MAX_SAMPLES (samples per ray slot). Push: see Push below.
// Gradients are of (sum over rays of the weighted loss) * grad_scale (1/rays for a mean).
#extension GL_GOOGLE_include_directive : require
#include "clear_stop.glsl"

layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int MAX_SAMPLES = 64;
layout(local_size_x_id = 0) in;

const uint SAMPLE_IN = 10u;
const uint RAY_IN = 16u;
const uint RAY_OUT = 16u;
const float ENTROPY_EPS = 1e-10;

layout(std430, set = 0, binding = 0) readonly buffer Samples { float si[]; };
layout(std430, set = 0, binding = 1) readonly buffer Rays { float ri[]; };
layout(std430, set = 0, binding = 2) buffer SampleGrads { float sg[]; };
layout(std430, set = 0, binding = 3) writeonly buffer RayOut { float ro[]; };
layout(std430, set = 0, binding = 4) writeonly buffer RayGrads { float rg[]; };
layout(std430, set = 0, binding = 5) readonly buffer SceneConstants { float scene_constants[]; };

layout(push_constant) uniform Push {
    uint rays;
    float grad_scale;
    float w_rgb;
    float w_airlight;
    float w_clear_entropy;
    float w_fog_entropy;
    float w_depth;
    float w_free_space;
    float free_space_margin;
    float airlight_lambda;
    float entropy_mask;
    uint printed_weighting;
} pc;

// g(x) = (1 - e^{-x}) / x and g'(x).
void g_dg(float x, out float g, out float dg) {
    if (x < 0.1) {
        g = 1.0 + x * (-0.5 + x * (1.0 / 6.0 + x * (-1.0 / 24.0 + x * (1.0 / 120.0))));
        dg = -0.5 + x * (1.0 / 3.0 + x * (-0.125 + x * (1.0 / 30.0 + x * (-1.0 / 144.0))));
    } else {
        float e = exp(-x);
        g = (1.0 - e) / x;
        dg = (e - g) / x;
    }
}

// alpha = 1 - e^{-tau} without cancellation.
float alpha_of(float tau) {
    float g, dg;
    g_dg(tau, g, dg);
    return tau * g;
}

vec3 vload(uint base) { return vec3(si[base], si[base + 1u], si[base + 2u]); }

void main() {
    uint ray = gl_GlobalInvocationID.x;
    if (ray >= pc.rays) return;
    uint rb = ray * RAY_IN;
    int n = min(int(ri[rb]), MAX_SAMPLES);
    vec3 pixel = vec3(ri[rb + 1u], ri[rb + 2u], ri[rb + 3u]);
    float depth_target = ri[rb + 4u];
    float tail_sigma = ri[rb + 5u];
    float tail_len = ri[rb + 6u];
    vec3 tail_cp = vec3(ri[rb + 7u], ri[rb + 8u], ri[rb + 9u]);
    vec3 c_bg = vec3(ri[rb + 10u], ri[rb + 11u], ri[rb + 12u]);
    uint s0 = ray * uint(MAX_SAMPLES);

    // Pass 1: forward composite; remember the transmittances before each sample.
    float tf = 1.0, tc = 1.0, tp = 1.0;
    vec3 foggy = vec3(0.0), clear = vec3(0.0);
    float depth = 0.0, transmission = 0.0, opacity = 0.0, alpha_sum = 0.0;
    // Segments ending before this lie in the air the depth sensor saw through (none without a
    // target: the bound is then negative).
    float free_end = (1.0 - pc.free_space_margin) * depth_target;
    float loss_free = 0.0;
    for (int i = 0; i < n; ++i) {
        uint b = (s0 + uint(i)) * SAMPLE_IN;
        float t = si[b], d = si[b + 1u], sc = si[b + 2u], sp = si[b + 6u];
        vec3 cc = vload(b + 3u), cp = vload(b + 7u);
        uint gb = (s0 + uint(i)) * 8u;
        sg[gb] = tf;
        sg[gb + 1u] = tc;
        sg[gb + 2u] = tp;
        float g, dg;
        g_dg((sc + sp) * d, g, dg);
        foggy += tf * d * g * (sc * cc + sp * cp);
        float wc = tc * alpha_of(sc * d);
        clear += wc * cc;
        depth += wc * (t + 0.5 * d);
        transmission += wc * tp;
        opacity += wc;
        alpha_sum += alpha_of((sc + sp) * d);
        if (depth_target >= 0.0 && t + d <= free_end) loss_free += sc * d;
        tf *= exp(-(sc + sp) * d);
        tc *= exp(-sc * d);
        tp *= exp(-sp * d);
    }
    float tt = tail_sigma == 0.0 ? 1.0 : exp(-tail_sigma * tail_len);
    vec3 tail_color = (1.0 - tt) * tail_cp + tt * c_bg;
    foggy += tf * tail_color;
    clear += tc * c_bg;
    transmission += tc * tp * tt;

    // Pass 2: the entropies and their mean-gradient terms (need the totals from pass 1).
    bool clear_on = opacity >= pc.entropy_mask && n > 0;
    bool fog_on = alpha_sum >= pc.entropy_mask && n > 0;
    float h_clear = 0.0, m_clear = 0.0, h_fog = 0.0, m_fog = 0.0;
    for (int i = 0; i < n; ++i) {
        uint b = (s0 + uint(i)) * SAMPLE_IN;
        float d = si[b + 1u], sc = si[b + 2u], sp = si[b + 6u];
        uint gb = (s0 + uint(i)) * 8u;
        if (clear_on) {
            float p = sg[gb + 1u] * alpha_of(sc * d) / opacity;
            float l = log(p + ENTROPY_EPS);
            h_clear -= p * l;
            m_clear += p * (-l - p / (p + ENTROPY_EPS));
        }
        if (fog_on) {
            float q = alpha_of((sc + sp) * d) / alpha_sum;
            float l = log(q + ENTROPY_EPS);
            h_fog -= q * l;
            m_fog += q * (-l - q / (q + ENTROPY_EPS));
        }
    }

    // Losses.
    vec3 diff = foggy - pixel;
    float loss_rgb = dot(diff, diff) / 3.0;
    float loss_depth = 0.0;
    float depth_err = 0.0;
    if (depth_target >= 0.0) {
        depth_err = depth - depth_target;
        loss_depth = depth_err * depth_err;
    }
    vec3 prior = vec3(scene_constants[6], scene_constants[7], scene_constants[8]);
    float z2;
    if (pc.printed_weighting != 0u) {
        float dl = min(transmission - 1.0, -1e-6);
        z2 = 1.0 / (dl * dl);
    } else {
        float l = clamp(transmission, 1e-6, 1.0);
        z2 = ((1.0 - l) / l) * ((1.0 - l) / l);
    }
    z2 = min(z2, 1e12);
    vec3 cbar = (z2 * pixel + pc.airlight_lambda * prior) / (z2 + pc.airlight_lambda);
    float loss_air = 0.0;

    // Pass 3: backward, last sample first, with the suffix sums of what lies behind.
    vec3 gc = pc.w_rgb * 2.0 * diff / 3.0 * pc.grad_scale;
    float suffix_rgb = tf * dot(gc, tail_color);
    float suffix_w = 0.0;  // sum_{i>j} w_c,i v_i for the clear-weight terms
    float tc_after = tc;
    for (int i = n - 1; i >= 0; --i) {
        uint b = (s0 + uint(i)) * SAMPLE_IN;
        float t = si[b], d = si[b + 1u], sc = si[b + 2u], sp = si[b + 6u];
        vec3 cc = vload(b + 3u), cp = vload(b + 7u);
        uint gb = (s0 + uint(i)) * 8u;
        float tb = sg[gb];
        float tcb = sg[gb + 1u];
        float g, dg;
        g_dg((sc + sp) * d, g, dg);
        float ph = d * g, dph = d * d * dg;
        vec3 m = sc * cc + sp * cp;
        float gm = dot(gc, m);
        float through_t = -d * suffix_rgb;
        float d_sc = tb * (dph * gm + ph * dot(gc, cc)) + through_t;
        float d_sp = tb * (dph * gm + ph * dot(gc, cp)) + through_t;
        vec3 d_cc = tb * ph * sc * gc;
        vec3 d_cp = tb * ph * sp * gc;
        suffix_rgb += tb * ph * gm;

        // Clear weights: entropy and depth, dL/dw_i = v_i.
        float wc = tcb * alpha_of(sc * d);
        float v = 0.0;
        if (clear_on) {
            float p = wc / opacity;
            v += pc.w_clear_entropy * ((-log(p + ENTROPY_EPS) - p / (p + ENTROPY_EPS)) - m_clear) / opacity;
        }
        if (depth_target >= 0.0) v += pc.w_depth * 2.0 * depth_err * (t + 0.5 * d);
        v *= pc.grad_scale;
        d_sc += (tc_after * v - suffix_w) * d;
        if (depth_target >= 0.0 && t + d <= free_end) d_sc += pc.w_free_space * d * pc.grad_scale;
        suffix_w += wc * v;
        tc_after = tcb;

        // Fog entropy: -H(alpha_F / A), to sigma_p only.
        if (fog_on) {
            float q = alpha_of((sc + sp) * d) / alpha_sum;
            float dh = ((-log(q + ENTROPY_EPS) - q / (q + ENTROPY_EPS)) - m_fog) / alpha_sum;
            d_sp += -pc.w_fog_entropy * dh * d * exp(-(sc + sp) * d) * pc.grad_scale;
        }

        // Airlight: c_p towards cbar (l detached).
        vec3 e = cp - cbar;
        loss_air += dot(e, e);
        d_cp += pc.w_airlight * 2.0 * e / (3.0 * float(n)) * pc.grad_scale;

        // Behind clear transmittance CLEAR_STOP_T the networks get no gradient (what a
        // render skips there, training does not learn from: instant-ngp's termination), so
        // those samples' rows are exact zeros that hash_encode_backward skips.
        if (tcb < CLEAR_STOP_T) {
            d_sc = 0.0;
            d_cc = vec3(0.0);
        }
        sg[gb] = d_sc;
        sg[gb + 1u] = d_cc.r;
        sg[gb + 2u] = d_cc.g;
        sg[gb + 3u] = d_cc.b;
        sg[gb + 4u] = d_sp;
        sg[gb + 5u] = d_cp.r;
        sg[gb + 6u] = d_cp.g;
        sg[gb + 7u] = d_cp.b;
    }
    if (n > 0) loss_air /= 3.0 * float(n);

    uint gr = ray * 8u;
    float d_tail_sigma = 0.0;
    if (tail_sigma != 0.0 && !isinf(tail_len)) d_tail_sigma = tf * dot(gc, c_bg - tail_cp) * (-tail_len * tt);
    vec3 d_tail_cp = tf * (1.0 - tt) * gc;
    vec3 d_bg = tf * tt * gc;
    rg[gr] = d_tail_sigma;
    rg[gr + 1u] = d_tail_cp.r;
    rg[gr + 2u] = d_tail_cp.g;
    rg[gr + 3u] = d_tail_cp.b;
    rg[gr + 4u] = d_bg.r;
    rg[gr + 5u] = d_bg.g;
    rg[gr + 6u] = d_bg.b;
    rg[gr + 7u] = 0.0;

    float loss_clear = clear_on ? h_clear : 0.0;
    float loss_fog = fog_on ? -h_fog : 0.0;
    uint ob = ray * RAY_OUT;
    ro[ob] = foggy.r;
    ro[ob + 1u] = foggy.g;
    ro[ob + 2u] = foggy.b;
    ro[ob + 3u] = clear.r;
    ro[ob + 4u] = clear.g;
    ro[ob + 5u] = clear.b;
    ro[ob + 6u] = depth;
    // Without a medium the sum is 1 in exact arithmetic; f32 rounding must not report l > 1.
    ro[ob + 7u] = clamp(transmission, 0.0, 1.0);
    ro[ob + 8u] = opacity;
    ro[ob + 9u] = loss_rgb;
    ro[ob + 10u] = loss_air;
    ro[ob + 11u] = loss_clear;
    ro[ob + 12u] = loss_fog;
    ro[ob + 13u] = loss_depth;
    ro[ob + 14u] = pc.w_rgb * loss_rgb + pc.w_airlight * loss_air + pc.w_clear_entropy * loss_clear
        + pc.w_fog_entropy * loss_fog + pc.w_depth * loss_depth + pc.w_free_space * loss_free;
    ro[ob + 15u] = loss_free;
}
