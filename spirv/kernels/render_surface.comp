#version 450
// render_surface: what the fusion needs of a render, kept on the GPU as the render program
// runs (reference::fusion::surface is the spec). For ray r of the chunk (pixel first_ray + r
// of camera `frame`):
//   target[pixel]: the clear render (compositing space) and the medium transmission, for the
//     camera rendered last (dehaze_fused reads its target frame's here);
//   surfaces[frame's first pixel + pixel] (frames only, not the new-camera slot): the surface
//     distance along the ray (the measured one where the frame has depth, else the fitted one
//     where the clear scene is opaque, else 0), its standard deviation and the render's medium
//     transmission (the fusion's path through a medium it does not integrate itself). Where
//     the frames' depth is a prior the fit was given rather than a measurement (read from the
//     haze of a clip without depth: depth_prior), the fitted surface alone.
//
// Dispatch: one invocation per ray, ceil(rays / WG) workgroups, after render_loss.
// Bindings: 0 cameras (read, see camera.glsl), 1 rays (read: slot 4 the measured distance or
//           -1), 2 ray_out (read: clear 3..5, distance 6, transmission 7, opacity 8),
//           3 render_params (read: frame, first_ray, depth_prior), 4 surfaces (write, 3 floats per pixel
//           of every frame), 5 target (write, 4 floats per pixel of the largest camera).
// Specialization: 0 WG. Push: rays, frames (cameras below this index are frames).
#extension GL_GOOGLE_include_directive : require
layout(constant_id = 0) const int WG = 64;
layout(local_size_x_id = 0) in;

const uint RAY_IN = 16u;
const uint RAY_OUT = 16u;
const float MIN_OPACITY = 0.5;

layout(std430, set = 0, binding = 0) readonly buffer Cameras { float cam[]; };
layout(std430, set = 0, binding = 1) readonly buffer Rays { float ri[]; };
layout(std430, set = 0, binding = 2) readonly buffer RayOut { float ro[]; };
layout(std430, set = 0, binding = 3) readonly buffer RenderParams {
    uint frame;
    uint first_ray;
    float fog_scale;
    uint depth_prior;
} rp;
layout(std430, set = 0, binding = 4) writeonly buffer Surfaces { float surfaces[]; };
layout(std430, set = 0, binding = 5) writeonly buffer Target { float target[]; };

layout(push_constant) uniform Push {
    uint rays;
    uint frames;
} pc;

#include "camera.glsl"

void main() {
    uint r = gl_GlobalInvocationID.x;
    if (r >= pc.rays) return;
    uint c = rp.frame * CAM;
    uint p = rp.first_ray + r;
    if (p >= camera_width(c) * camera_height(c)) return;
    uint o = r * RAY_OUT;
    target[4u * p] = ro[o + 3u];
    target[4u * p + 1u] = ro[o + 4u];
    target[4u * p + 2u] = ro[o + 5u];
    target[4u * p + 3u] = ro[o + 7u];
    if (rp.frame >= pc.frames) return;
    float measured = rp.depth_prior != 0u ? -1.0 : ri[r * RAY_IN + 4u];
    float fitted = ro[o + 6u];
    bool opaque = ro[o + 8u] >= MIN_OPACITY;
    float d = 0.0;
    float sd = 0.0;
    if (measured > 0.0) {
        d = measured;
        sd = opaque ? measured * max(abs(measured - fitted) / measured, 0.01) : 0.05 * measured;
    } else if (opaque) {
        d = fitted;
        sd = 0.05 * fitted;
    }
    uint px = camera_first_pixel(c) + p;
    surfaces[3u * px] = d;
    surfaces[3u * px + 1u] = sd;
    surfaces[3u * px + 2u] = ro[o + 7u];
}
