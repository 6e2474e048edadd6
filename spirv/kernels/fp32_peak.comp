#version 450
// fp32_peak: measures the device's FP32 multiply-add throughput (benchmark only).
// Eight independent vec4 chains a = a * m + c per iteration: 64 FLOP per invocation and
// iteration, counted as 2 per multiply-add whether or not the device fuses them.
// Dispatch: any 1-D grid. Bindings: 0 out (write, one float per invocation: defeats
// dead-code elimination). Specialization: 0 WG. Push: iterations, m, c.
layout(constant_id = 0) const int WG = 64;
layout(local_size_x_id = 0) in;

layout(std430, set = 0, binding = 0) writeonly buffer Out { float outv[]; };
layout(push_constant) uniform Push { uint iterations; float m; float c; } pc;

void main() {
    float s = float(gl_GlobalInvocationID.x) * 1e-7;
    vec4 a0 = vec4(s), a1 = vec4(s + 1.0), a2 = vec4(s + 2.0), a3 = vec4(s + 3.0);
    vec4 a4 = vec4(s + 4.0), a5 = vec4(s + 5.0), a6 = vec4(s + 6.0), a7 = vec4(s + 7.0);
    for (uint k = 0u; k < pc.iterations; ++k) {
        a0 = a0 * pc.m + pc.c; a1 = a1 * pc.m + pc.c; a2 = a2 * pc.m + pc.c; a3 = a3 * pc.m + pc.c;
        a4 = a4 * pc.m + pc.c; a5 = a5 * pc.m + pc.c; a6 = a6 * pc.m + pc.c; a7 = a7 * pc.m + pc.c;
    }
    vec4 t = a0 + a1 + a2 + a3 + a4 + a5 + a6 + a7;
    outv[gl_GlobalInvocationID.x] = t.x + t.y + t.z + t.w;
}
