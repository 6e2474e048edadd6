#version 450
// field_color_input: the colour MLP's input row per sample: the density MLP's geometry
// features (outputs 1..GEO) followed by the degree-3 spherical harmonics of the ray direction
// (reference::field::spherical_harmonics), zero padding to in_stride.
//
// Dispatch: one invocation per sample. Bindings: 0 density_out (read, rows of d_stride),
// 1 dirs (read, 4 floats per ray), 2 color_in (write, rows of in_stride).
// Specialization: 0 WG, 1 GEO, 2 SAMPLES (per ray), 3 VIEW_DEPENDENT (0: the SH inputs are
// zero, so a surface has one colour from every direction). Push: samples, d_stride, in_stride.
layout(constant_id = 0) const int WG = 64;
layout(constant_id = 1) const int GEO = 15;
layout(constant_id = 2) const int SAMPLES = 32;
layout(constant_id = 3) const int VIEW_DEPENDENT = 1;
layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) readonly buffer DOut { float d_out[]; };
layout(std430, set = 0, binding = 1) readonly buffer Dirs { float dirs[]; };
layout(std430, set = 0, binding = 2) writeonly buffer CIn { float c_in[]; };

layout(push_constant) uniform Push {
    uint samples;
    uint d_stride;
    uint in_stride;
} pc;

void main() {
    uint s = gl_GlobalInvocationID.x;
    if (s >= pc.samples) return;
    uint r = s / uint(SAMPLES);
    float x = dirs[4u * r], y = dirs[4u * r + 1u], z = dirs[4u * r + 2u];
    uint o = s * pc.in_stride;
    for (int k = 0; k < GEO; ++k) c_in[o + uint(k)] = d_out[s * pc.d_stride + 1u + uint(k)];
    float xx = x * x, yy = y * y, zz = z * z;
    float sh[16] = float[16](
        0.28209479177387814,
        -0.48860251190291987 * y,
        0.48860251190291987 * z,
        -0.48860251190291987 * x,
        1.0925484305920792 * x * y,
        -1.0925484305920792 * y * z,
        0.94617469575756 * zz - 0.31539156525252,
        -1.0925484305920792 * x * z,
        0.54627421529603959 * (xx - yy),
        0.59004358992664352 * y * (-3.0 * xx + yy),
        2.8906114426405538 * x * y * z,
        0.45704579946446572 * y * (1.0 - 5.0 * zz),
        0.3731763325901154 * z * (5.0 * zz - 3.0),
        0.45704579946446572 * x * (1.0 - 5.0 * zz),
        1.4453057213202769 * z * (xx - yy),
        0.59004358992664352 * x * (-xx + 3.0 * yy));
    for (int k = 0; k < 16; ++k) c_in[o + uint(GEO + k)] = VIEW_DEPENDENT != 0 ? sh[k] : 0.0;
    for (uint k = uint(GEO + 16); k < pc.in_stride; ++k) c_in[o + k] = 0.0;
}
