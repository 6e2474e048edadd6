#version 450
// frame_upload: moves one chunk of a frame from the staging buffer into the scene's frame
// buffers, so that a frame joining a scene (a ring slot overwritten by a stream) is uploaded by
// one program recorded at creation: nothing is created per frame.
//   pixels[first + i] = src[pixel words + i], depth[first + i] = src[depth words + i], i < count;
//   cameras[slot * CAM + k] = src[HEADER + k] (when slot != NO_SLOT);
//   train_frames[k] = src[HEADER + CAM + k], k < train_words.
// Source layout (u32 words): HEADER words (slot, first, count, train_words), CAM camera words,
// TRAIN (push: train_capacity) words of the training list, then `chunk` RGBA8 pixel words and
// `chunk` depth words.
//
// Dispatch: one invocation per word, ceil(max(chunk, CAM, train_capacity) / WG) workgroups.
// Bindings: 0 source (read, the staging buffer), 1 cameras, 2 pixels, 3 depth, 4 train_frames
// (write). Specialization: 0 WG. Push: train_capacity, chunk.
layout(constant_id = 0) const int WG = 64;
layout(local_size_x_id = 0) in;

const uint HEADER = 8u;
const uint CAM = 24u;
const uint NO_SLOT = 0xFFFFFFFFu;

layout(std430, set = 0, binding = 0) readonly buffer Source { uint src[]; };
layout(std430, set = 0, binding = 1) writeonly buffer Cameras { uint cam[]; };
layout(std430, set = 0, binding = 2) writeonly buffer Pixels { uint pixels[]; };
layout(std430, set = 0, binding = 3) writeonly buffer Depth { uint depth[]; };
layout(std430, set = 0, binding = 4) writeonly buffer Train { uint train_frames[]; };

layout(push_constant) uniform Push {
    uint train_capacity;
    uint chunk;
} pc;

void main() {
    uint i = gl_GlobalInvocationID.x;
    uint slot = src[0];
    uint first = src[1];
    uint count = src[2];
    uint train_words = src[3];
    uint pixel_words = HEADER + CAM + pc.train_capacity;
    if (i < count) {
        pixels[first + i] = src[pixel_words + i];
        depth[first + i] = src[pixel_words + pc.chunk + i];
    }
    if (slot != NO_SLOT && i < CAM) cam[slot * CAM + i] = src[HEADER + i];
    if (i < train_words) train_frames[i] = src[HEADER + CAM + i];
}
