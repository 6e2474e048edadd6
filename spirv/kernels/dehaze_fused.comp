#version 450
// dehaze_fused: every pixel of a frame dehazed (reference::fusion::dehaze_pixel is the spec).
// Where the frame measured the pixel's surface (MODE_FUSED; or its sensor missed the pixel amid
// measured ones on one surface, hole_surface; or, with fitted_surfaces, a clip whose depth is
// the fit's prior, wherever its fitted surface is seen through the fog at least as well as the
// per-pixel blend trusts it, fitted_surface_fused), its point X = o + t d is found in
// every frame that sees it (its own distance there agrees: the occlusion test; its pixel
// footprint at X is not much coarser; its inversion agrees with the frame's own within
// `consistency` combined sigma), each observation is inverted through its own path (the
// homogeneous fog's, MODE_FUSED; a height fog's, MODE_FUSED_HEIGHT; or the transmission that
// view's render saw at the pixel, MODE_FUSED_RENDERED, for a medium the kernel does not
// integrate), and they are fused by
// inverse variance with the clear render (the noise model of reference::fusion). Elsewhere (and
// everywhere in MODE_PER_PIXEL) the observation is inverted, through the measured fog along the
// fitted surface in MODE_FUSED and MODE_FUSED_HEIGHT, else through the render's transmission,
// and blended with the render where the fog hides the surface, except where the pixel has no
// surface at all (measured or fitted: the sky) or, in MODE_FUSED, cannot be told from the
// airlight: returned as observed. Each fused colour (and in MODE_FUSED each dehazed one) is then
// moved toward the observation where it departs from it by no more than its own noise
// (shrink_to_observation).
// MODE_AS_IS returns the observation. Output per pixel (8 floats): colour
// (compositing space), its standard deviation (mean over channels), views fused, 1 if fused,
// the observation's weight in the colour (1 where returned as observed; 1 - k where shrunk).
//
// Dispatch: one invocation per output pixel of the chunk, ceil(count / WG) workgroups.
// Bindings: 0 cameras (read, see camera.glsl), 1 pixels (read, RGBA8), 2 depth (read, z-depth,
//           0 = none), 3 surfaces (read: distance, its std and the render's transmission per
//           pixel of every frame, from render_surface), 4 target (read: the target frame's clear render and transmission,
//           from render_surface), 5 params (read: the record below), 6 out (write).
// Specialization: 0 WG, 1 LINEAR. Push: count (pixels in this chunk).
#extension GL_GOOGLE_include_directive : require
layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int LINEAR = 1;
layout(local_size_x_id = 0) in;

const uint MODE_AS_IS = 0u;
const uint MODE_PER_PIXEL = 1u;
const uint MODE_FUSED = 2u;
const uint MODE_FUSED_RENDERED = 3u;
const uint MODE_FUSED_HEIGHT = 4u;
const uint SURFACE = 3u;

layout(std430, set = 0, binding = 0) readonly buffer Cameras { float cam[]; };
layout(std430, set = 0, binding = 1) readonly buffer Pixels { uint pixels[]; };
layout(std430, set = 0, binding = 2) readonly buffer Depth { float depth[]; };
layout(std430, set = 0, binding = 3) readonly buffer Surfaces { float surfaces[]; };
layout(std430, set = 0, binding = 4) readonly buffer Target { float target[]; };
layout(std430, set = 0, binding = 5) readonly buffer Params {
    uint frame;        // the frame dehazed
    uint first;        // its first pixel of this chunk
    uint frames;       // views
    uint mode;
    float sigma_p;     // homogeneous extinction, 1 / scene unit
    float airlight_r;  // airlight, compositing space
    float airlight_g;
    float airlight_b;
    float observation; // the noise model (reference::fusion::NoiseModel)
    float optical_depth_rel;
    float airlight_std;
    float resampling;
    float render_std;
    float occlusion_rel;
    float max_footprint_ratio;
    float min_transmission;
    float consistency;
    float misregistration;
    float blend;       // the per-pixel blend's tau (reference::fusion::NoiseModel::blend)
    float up_x;        // MODE_FUSED_HEIGHT: sigma_p e^{-(up . x - base) / scale}
    float up_y;
    float up_z;
    float base;
    float scale;
    float airlight_chi2; // reference::fusion::AIRLIGHT_LIKE_CHI2
    float hole_neighbours; // reference::fusion::HOLE_MIN_NEIGHBOURS
    uint fitted_surfaces;  // 1: the fitted surfaces are fused (reference::fusion::fitted_surface_fused)
} prm;
layout(std430, set = 0, binding = 6) writeonly buffer Out { float outv[]; };

layout(push_constant) uniform Push {
    uint count;
} pc;

#include "camera.glsl"

vec3 pixel_color(uint index) { return decode_pixel(pixels[index], LINEAR != 0); }

// One inversion: colour, independent variance, shared standard deviation (per channel).
struct Observation {
    vec3 color;
    vec3 var;
    vec3 shared_std;
};

// (1 - e^{-x}) / x (reference::height_fog::mean_decay), by its series near 0 where f32
// cancellation would cost digits.
float mean_decay(float x) {
    x = max(x, -50.0);
    if (abs(x) < 1e-2) return 1.0 - x * (0.5 - x * (1.0 / 6.0 - x / 24.0));
    return (1.0 - exp(-x)) / x;
}

// The optical depth of the path from camera `o` to the point `x` at distance d that pixel
// `index` (of all frames) sees.
float optical_depth(vec3 o, vec3 x, float d, uint index) {
    if (prm.mode == MODE_FUSED_RENDERED) {
        float l = surfaces[SURFACE * index + 2u];
        return l > 0.0 ? -log(min(l, 1.0)) : 1e30;
    }
    if (prm.mode == MODE_FUSED_HEIGHT) {
        vec3 up = vec3(prm.up_x, prm.up_y, prm.up_z);
        float ho = dot(up, o) - prm.base;
        float hx = dot(up, x) - prm.base;
        return prm.sigma_p * d * exp(min(-ho / prm.scale, 50.0)) * mean_decay((hx - ho) / prm.scale);
    }
    return prm.sigma_p * d;
}

// Inverts observation `obs` (misregistration `slack`) through optical depth tau.
bool invert(vec3 obs, vec3 slack, float tau, vec3 a, out Observation o) {
    float l = exp(-tau);
    o.color = vec3(0.0);
    o.var = vec3(1.0);
    o.shared_std = vec3(0.0);
    if (l < prm.min_transmission) return false;
    vec3 mean_a = l < 1.0 ? a : vec3(0.0);
    vec3 excess = (obs - mean_a) / l;
    o.color = excess + mean_a;
    o.var = (prm.observation * prm.observation + slack * slack) / (l * l);
    vec3 fog_err = excess * (prm.optical_depth_rel * tau);
    float air_err = prm.airlight_std * (1.0 - l) / l;
    o.shared_std = sqrt(fog_err * fog_err + air_err * air_err);
    return true;
}

// Bilinear sample at continuous pixel coordinates (edges clamped) and the range of its taps.
vec3 bilinear(uint c, vec2 uv, out vec3 range) {
    uint w = camera_width(c);
    uint h = camera_height(c);
    uint first = camera_first_pixel(c);
    vec2 q = clamp(uv - 0.5, vec2(0.0), vec2(float(w - 1u), float(h - 1u)));
    uint x0 = uint(floor(q.x));
    uint y0 = uint(floor(q.y));
    uint x1 = min(x0 + 1u, w - 1u);
    uint y1 = min(y0 + 1u, h - 1u);
    vec2 f = q - vec2(float(x0), float(y0));
    vec3 a = pixel_color(first + y0 * w + x0);
    vec3 b = pixel_color(first + y0 * w + x1);
    vec3 cc = pixel_color(first + y1 * w + x0);
    vec3 d = pixel_color(first + y1 * w + x1);
    range = max(max(a, b), max(cc, d)) - min(min(a, b), min(cc, d));
    return mix(mix(a, b, f.x), mix(cc, d, f.x), f.y);
}

// reference::fusion::hole_surface: pixel p of frame camera c, which the sensor missed, takes
// the mean of its measured neighbours (t, t_std) where they are one surface with its fitted t.
bool hole_surface(uint c, uint p, uint w, inout float t, inout float t_std) {
    uint h = camera_height(c);
    uint first = camera_first_pixel(c);
    int x = int(p % w);
    int y = int(p / w);
    float near[8];
    uint n = 0u;
    float sum = 0.0;
    for (int dy = -1; dy <= 1; ++dy) {
        for (int dx = -1; dx <= 1; ++dx) {
            int u = x + dx;
            int v = y + dy;
            if ((dx == 0 && dy == 0) || u < 0 || v < 0 || u >= int(w) || v >= int(h)) continue;
            uint k = first + uint(v) * w + uint(u);
            float d = surfaces[SURFACE * k];
            if (depth[k] > 0.0 && d > 0.0) {
                near[n] = d;
                sum += d;
                n += 1u;
            }
        }
    }
    if (float(n) < prm.hole_neighbours) return false;
    float m = sum / float(n);
    float spread = 0.0;
    for (uint k = 0u; k < n; ++k) spread = max(spread, abs(near[k] - m));
    if (spread > prm.occlusion_rel * m || abs(t - m) > prm.occlusion_rel * m) return false;
    t = m;
    t_std = max(spread, 0.01 * m);
    return true;
}

void write_out(uint i, vec3 color, float sd, float views, float fused, float observed) {
    uint o = 8u * i;
    outv[o] = color.r;
    outv[o + 1u] = color.g;
    outv[o + 2u] = color.b;
    outv[o + 3u] = sd;
    outv[o + 4u] = views;
    outv[o + 5u] = fused;
    outv[o + 6u] = observed;
    outv[o + 7u] = 0.0;
}

// reference::fusion::shrink_to_observation: toward the observation by the positive-part
// James-Stein factor, where the estimate departs from it by no more than its own noise.
// Returns the colour; `observed` is the observation's weight in it, 1 - k.
vec3 shrink_to_observation(vec3 estimate, vec3 obs, float var, out float observed) {
    vec3 d = estimate - obs;
    float d2 = dot(d, d);
    float k = d2 > 0.0 && !isinf(var) && !isnan(var) ? max(1.0 - var / d2, 0.0) : 0.0;
    observed = 1.0 - k;
    return obs + k * d;
}

void main() {
    uint i = gl_GlobalInvocationID.x;
    if (i >= pc.count) return;
    uint tc = prm.frame * CAM;
    uint w = camera_width(tc);
    uint p = prm.first + i;
    if (p >= w * camera_height(tc)) return;
    uint index = camera_first_pixel(tc) + p;
    vec3 obs = pixel_color(index);
    if (prm.mode == MODE_AS_IS) {
        write_out(i, obs, 0.0, 0.0, 0.0, 1.0);
        return;
    }
    vec3 render = vec3(target[4u * p], target[4u * p + 1u], target[4u * p + 2u]);
    vec3 a = vec3(prm.airlight_r, prm.airlight_g, prm.airlight_b);
    float t = surfaces[SURFACE * index];
    float t_std = surfaces[SURFACE * index + 1u];
    bool fusing = prm.mode >= MODE_FUSED;
    float z_to_distance;
    vec3 dir = camera_ray(tc, vec2(float(p % w) + 0.5, float(p / w) + 0.5), z_to_distance);
    vec3 o = camera_origin(tc);
    bool measured = depth[index] > 0.0 && t > 0.0;
    if (prm.fitted_surfaces != 0u) {
        // reference::fusion::fitted_surface_fused: where the observation outweighs the render
        // in the per-pixel blend (the frames' depth is the fit's prior, not a measurement).
        measured = t > 0.0 && exp(-optical_depth(o, o + t * dir, t, index)) >= prm.blend;
    } else if (fusing && !measured && t > 0.0) {
        measured = hole_surface(tc, p, w, t, t_std);
    }
    if (fusing && measured) {
        vec3 x = o + t * dir;
        float footprint = t / cam[tc + 12u];
        Observation anchor;
        bool has_anchor = invert(obs, vec3(0.0), optical_depth(o, x, t, index), a, anchor);
        vec3 sum = vec3(0.0);
        vec3 weight = vec3(0.0);
        vec3 shared_sum = vec3(0.0);
        uint used = 0u;
        float k2 = prm.consistency * prm.consistency;
        for (uint g = 0u; g < prm.frames; ++g) {
            Observation ob;
            if (g == prm.frame) {
                if (!has_anchor) continue;
                ob = anchor;
            } else {
                uint gc = g * CAM;
                vec2 uv;
                if (!camera_project(gc, x, uv)) continue;
                vec3 og = camera_origin(gc);
                float d = distance(og, x);
                uint gw = camera_width(gc);
                uint seen_at = camera_first_pixel(gc) + uint(uv.y) * gw + uint(uv.x);
                float seen = surfaces[SURFACE * seen_at];
                if (!(seen > 0.0) || abs(seen - d) > prm.occlusion_rel * d) continue;
                if (d / cam[gc + 12u] > prm.max_footprint_ratio * footprint) continue;
                vec2 muv;
                float shift = camera_project(gc, x + t_std * dir, muv) ? distance(muv, uv) : cam[gc + 12u] * t_std / d;
                vec3 range;
                vec3 value = bilinear(gc, uv, range);
                if (!invert(value, range * ((prm.resampling + shift) * prm.misregistration), optical_depth(og, x, d, seen_at), a, ob)) continue;
                if (has_anchor) {
                    vec3 off = ob.color - anchor.color;
                    vec3 ds = ob.shared_std - anchor.shared_std;
                    bvec3 far_off = greaterThan(off * off, k2 * (ob.var + anchor.var + ds * ds));
                    if (any(far_off)) continue;
                }
            }
            sum += ob.color / ob.var;
            weight += 1.0 / ob.var;
            shared_sum += ob.shared_std / ob.var;
            used += 1u;
        }
        // The render is gated as the views are: left out where it disagrees with their mean.
        // The render's error grows as the fog hides the surface (reference::fusion::NoiseModel::render).
        float lt = max(exp(-optical_depth(o, x, t, index)), prm.min_transmission);
        float r2 = prm.render_std * prm.render_std / (lt * lt);
        bool agrees = true;
        for (int k = 0; k < 3; ++k) {
            if (weight[k] > 0.0) {
                float sh = shared_sum[k] / weight[k];
                float off = sum[k] / weight[k] - render[k];
                agrees = agrees && off * off <= k2 * (1.0 / weight[k] + sh * sh + r2);
            }
        }
        float render_w = agrees ? 1.0 / r2 : 0.0;
        vec3 color = render;
        vec3 sd = vec3(sqrt(r2));
        for (int k = 0; k < 3; ++k) {
            if (weight[k] > 0.0) {
                float sh = shared_sum[k] / weight[k];
                float wv = 1.0 / (1.0 / weight[k] + sh * sh);
                color[k] = (sum[k] / weight[k] * wv + render[k] * render_w) / (wv + render_w);
                sd[k] = sqrt(1.0 / (wv + render_w));
            }
        }
        color = clamp(color, 0.0, 1.0);
        float var = dot(sd, sd) / 3.0;
        float observed = 0.0;
        if (fusing) color = shrink_to_observation(color, obs, var, observed);
        write_out(i, color, sqrt(var), float(used), 1.0, observed);
        return;
    }
    // No surface, measured or fitted, or in MODE_FUSED (a homogeneous fog) an observation that
    // cannot be told from the airlight: the observation as it is (dehaze less).
    vec3 e = obs - a;
    float s2 = prm.observation * prm.observation + prm.airlight_std * prm.airlight_std;
    bool like_airlight = prm.mode == MODE_FUSED && dot(e, e) <= prm.airlight_chi2 * s2;
    if (!(t > 0.0) || like_airlight) {
        write_out(i, obs, prm.render_std, 0.0, 0.0, 1.0);
        return;
    }
    float tr = target[4u * p + 3u];
    float l = clamp(tr, 0.0, 1.0);
    if (!(tr == tr)) l = 0.0;
    if (prm.mode == MODE_FUSED || prm.mode == MODE_FUSED_HEIGHT) {
        // A fog the kernel integrates: the pixels it could not fuse go through it too, along
        // their fitted surface (reference::fusion::dehaze_pixel).
        l = exp(-optical_depth(o, o + t * dir, t, index));
    }
    float tau = prm.blend;
    float wb = l > 0.0 ? l * l / (l * l + tau * tau) : 0.0;
    vec3 inverted = wb > 0.0 ? (obs - a * (1.0 - l)) / l : render;
    vec3 color = clamp(wb * inverted + (1.0 - wb) * render, 0.0, 1.0);
    float lo = l / prm.observation;
    if (prm.mode == MODE_FUSED) {
        // The blend's error (its weights are not inverse variances); the render's grows as
        // 1 / l here as where it is fused.
        float lr = max(l, prm.min_transmission);
        float so = wb * prm.observation / lr;
        float sr = (1.0 - wb) * prm.render_std / lr;
        float var = so * so + sr * sr;
        float observed;
        vec3 shrunk = shrink_to_observation(color, obs, var, observed);
        write_out(i, shrunk, sqrt(var), 0.0, 0.0, observed);
        return;
    }
    float sd = 1.0 / sqrt(lo * lo + 1.0 / (prm.render_std * prm.render_std));
    write_out(i, color, sd, 0.0, 0.0, 0.0);
}
