#version 450
// sample_rays: rays and their sample segments for a batch, entirely on the GPU.
// Training (MODE 0): ray r picks a training frame and a pixel from a PCG hash of (seed, step,
// r), so every step of a multi-step submit draws new pixels with no host involvement; the
// pixel's colour (decoded to linear when LINEAR) and depth target go with it. Rendering
// (MODE 1): ray r is pixel (first_ray + r) of camera `frame`, in row-major order; both come from
// the render_params buffer so that one recorded program serves every chunk and frame.
// Rays go through the pinhole + OPENCV model (distortion removed by Newton iterations) in the
// OpenGL convention (camera looks down -z), as reference data::camera::ray.
// Samples: SAMPLES contiguous segments tiling [near, far], in the contracted distance
// g(t) = t / R for t <= R, 2 - R / t beyond (R = radius): linear near the cameras, uniform in
// disparity far away (mip-NeRF 360). Without an occupancy grid (OCC_RES 0) they are uniform in
// g; with one, cleared sampling (reference::sampling): CANDIDATES segments uniform in g get
// the clear-scene weights T (1 - exp(-sigma_c dt)) of the grid, mixed with a uniform FLOOR, and
// the segment boundaries are the quantiles of their CDF, so empty air costs few samples while
// every stretch of the medium is still integrated with its metric length. The field is
// evaluated at a point jittered inside each segment when training, at its midpoint when
// rendering. Positions are contracted (reference::field::contract) for the encoding only; t and
// delta stay metric.
//
// Dispatch: one invocation per ray, ceil(rays / WG) workgroups.
// Bindings: 0 cameras (read, CAM words per frame: c2w rows 0..11, fx fy cx cy 12..15,
//           k1 k2 p1 p2 16..19, then as uint bits: width 20, height 21, first pixel 22),
//           1 pixels (read, RGBA8 per pixel),
//           2 depth (read, z-depth per pixel, 0 = none), 3 train_frames (read, uint: the
//           count, then the frame indices; in a buffer, not the push constants, so that frames
//           joining a fit need no new recording),
//           4 optim_state (read: step + skipped seed the hash), 5 samples (write t, delta),
//           6 rays (write count, pixel, depth target, and frame / x / y in slots 13..15),
//           7 positions (write, 3 floats per sample), 8 dirs (write, 4 floats per ray),
//           9 render_params (read: frame, first_ray), 10 occupancy (read, OCC_RES^3 sigma_c
//           over the contracted cube, x fastest), 11 scene_constants (read: near, far,
//           radius, centre xyz: the normalisation, in a buffer so that the programs recorded at
//           creation serve every set of frames).
// Specialization: 0 WG, 1 SAMPLES, 2 MODE, 3 LINEAR, 4 OCC_RES (0: uniform), 5 CANDIDATES.
#extension GL_GOOGLE_include_directive : require
layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int SAMPLES = 32;
layout(constant_id = 2) const int MODE = 0;
layout(constant_id = 3) const int LINEAR = 1;
layout(constant_id = 4) const int OCC_RES = 0;
layout(constant_id = 5) const int CANDIDATES = 128;
const float FLOOR = 0.2;
layout(local_size_x_id = 0) in;

const uint SAMPLE_IN = 10u;
const uint RAY_IN = 16u;

layout(std430, set = 0, binding = 0) readonly buffer Cameras { float cam[]; };
layout(std430, set = 0, binding = 1) readonly buffer Pixels { uint pixels[]; };
layout(std430, set = 0, binding = 2) readonly buffer Depth { float depth[]; };
layout(std430, set = 0, binding = 3) readonly buffer Train { uint train_frames[]; };
layout(std430, set = 0, binding = 4) readonly buffer State { uint step; uint skipped; } st;
layout(std430, set = 0, binding = 5) writeonly buffer Samples { float si[]; };
layout(std430, set = 0, binding = 6) writeonly buffer Rays { float ri[]; };
layout(std430, set = 0, binding = 7) writeonly buffer Pos { float pos[]; };
layout(std430, set = 0, binding = 8) writeonly buffer Dirs { float dirs[]; };
layout(std430, set = 0, binding = 9) readonly buffer RenderParams { uint frame; uint first_ray; } rp;
layout(std430, set = 0, binding = 10) readonly buffer Occupancy { float occ[]; };
layout(std430, set = 0, binding = 11) readonly buffer SceneConstants {
    float near;
    float far;
    float radius;
    float centre_x;
    float centre_y;
    float centre_z;
} norm;

#include "camera.glsl"

layout(push_constant) uniform Push {
    uint rays;
    uint seed;
} pc;

uint pcg(uint v) {
    uint state = v * 747796405u + 2891336453u;
    uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

float unit_float(inout uint h) {
    h = pcg(h);
    return float(h >> 8u) * (1.0 / 16777216.0);
}

vec3 contract(vec3 p) {
    vec3 q = (p - vec3(norm.centre_x, norm.centre_y, norm.centre_z)) / norm.radius;
    float n = max(abs(q.x), max(abs(q.y), abs(q.z)));
    float s = n <= 1.0 ? 1.0 : (2.0 - 1.0 / n) / n;
    return q * s * 0.25 + 0.5;
}

float g_of(float t) { return t <= norm.radius ? t / norm.radius : 2.0 - norm.radius / t; }
float t_of(float s) {
    float g = mix(g_of(norm.near), g_of(norm.far), s);
    return g <= 1.0 ? g * norm.radius : norm.radius / (2.0 - g);
}

float occ_sigma(vec3 q) {
    ivec3 c = clamp(ivec3(floor(q * float(OCC_RES))), ivec3(0), ivec3(OCC_RES - 1));
    return occ[(c.z * OCC_RES + c.y) * OCC_RES + c.x];
}

// Clear-scene weight of candidate j; `trans` carries the clear transmittance along the ray.
// The optical depth per candidate is capped at `cap` (one per grid cell's length), so that the
// weight of a cell the coarse grid marks dense spreads over the whole cell (the surface is
// somewhere inside it) instead of piling up at its entry.
float candidate_weight(int j, vec3 origin, vec3 dir, float cap, inout float trans) {
    float t0 = t_of(float(j) / float(CANDIDATES));
    float t1 = t_of(float(j + 1) / float(CANDIDATES));
    float tau = min(occ_sigma(contract(origin + 0.5 * (t0 + t1) * dir)) * (t1 - t0), cap);
    float alpha = 1.0 - exp(-tau);
    float w = trans * alpha;
    trans *= 1.0 - alpha;
    return w;
}

// Sample i of ray r: the segment [t_of(s0), t_of(s1)] and its field point.
void emit(uint r, int i, float s0, float s1, vec3 origin, vec3 dir, inout uint h) {
    float t0 = t_of(s0);
    float t1 = t_of(s1);
    float jitter = MODE == 0 ? unit_float(h) : 0.5;
    float te = t0 + jitter * (t1 - t0);
    uint s = r * uint(SAMPLES) + uint(i);
    si[s * SAMPLE_IN] = t0;
    si[s * SAMPLE_IN + 1u] = t1 - t0;
    vec3 q = contract(origin + te * dir);
    pos[3u * s] = q.x;
    pos[3u * s + 1u] = q.y;
    pos[3u * s + 2u] = q.z;
}

void main() {
    uint r = gl_GlobalInvocationID.x;
    if (r >= pc.rays) return;
    uint h = pcg(pc.seed ^ pcg((st.step + st.skipped) * 0x9E3779B9u ^ pcg(r)));
    uint frame;
    uint px;
    uint py;
    uint c;
    if (MODE == 0) {
        frame = train_frames[1u + pcg(h) % train_frames[0]];
        h = pcg(h + 1u);
        c = frame * CAM;
        uint w = floatBitsToUint(cam[c + 20u]);
        uint hh = floatBitsToUint(cam[c + 21u]);
        uint pick = pcg(h) % (w * hh);
        px = pick % w;
        py = pick / w;
    } else {
        frame = rp.frame;
        c = frame * CAM;
        uint w = floatBitsToUint(cam[c + 20u]);
        uint hh = floatBitsToUint(cam[c + 21u]);
        uint p = min(rp.first_ray + r, w * hh - 1u);
        px = p % w;
        py = p / w;
    }
    uint pixel_index = camera_first_pixel(c) + py * camera_width(c) + px;
    float z_to_distance;
    vec3 dir = camera_ray(c, vec2(float(px) + 0.5, float(py) + 0.5), z_to_distance);
    vec3 origin = camera_origin(c);
    vec3 col = decode_pixel(pixels[pixel_index], LINEAR != 0);
    float z = depth[pixel_index];

    uint rb = r * RAY_IN;
    ri[rb] = float(SAMPLES);
    ri[rb + 1u] = col.r;
    ri[rb + 2u] = col.g;
    ri[rb + 3u] = col.b;
    ri[rb + 4u] = z > 0.0 ? z * z_to_distance : -1.0;
    ri[rb + 13u] = float(frame);
    ri[rb + 14u] = float(px);
    ri[rb + 15u] = float(py);
    dirs[4u * r] = dir.x;
    dirs[4u * r + 1u] = dir.y;
    dirs[4u * r + 2u] = dir.z;
    dirs[4u * r + 3u] = 0.0;

    if (OCC_RES == 0) {
        for (int i = 0; i < SAMPLES; ++i) {
            emit(r, i, float(i) / float(SAMPLES), float(i + 1) / float(SAMPLES), origin, dir, h);
        }
        return;
    }
    // Two passes over the candidates (no per-ray arrays): the total weight, then the CDF walk
    // that emits a segment at every quantile i / SAMPLES it crosses.
    // A cell spans 4 / OCC_RES of g (the contracted cube is g in [0, 2] either side).
    float cap = (g_of(norm.far) - g_of(norm.near)) / float(CANDIDATES) * float(OCC_RES) / 4.0;
    float trans = 1.0;
    float total = 0.0;
    for (int j = 0; j < CANDIDATES; ++j) total += candidate_weight(j, origin, dir, cap, trans);
    float m = float(CANDIDATES);
    trans = 1.0;
    float acc = 0.0;
    float prev = 0.0;
    int i = 1;
    for (int j = 0; j < CANDIDATES; ++j) {
        float w = candidate_weight(j, origin, dir, cap, trans);
        w = total > 0.0 ? (1.0 - FLOOR) * w / total + FLOOR / m : 1.0 / m;
        while (i < SAMPLES && acc + w >= float(i) / float(SAMPLES)) {
            float s = (float(j) + (float(i) / float(SAMPLES) - acc) / w) / m;
            emit(r, i - 1, prev, s, origin, dir, h);
            prev = s;
            ++i;
        }
        acc += w;
    }
    for (; i < SAMPLES; ++i) {
        emit(r, i - 1, prev, 1.0, origin, dir, h);
        prev = 1.0;
    }
    emit(r, SAMPLES - 1, prev, 1.0, origin, dir, h);
}
