// The camera model shared by the kernels, as reference data::camera: pinhole + OPENCV
// distortion (k1 k2 p1 p2; removed by Newton iterations), OpenGL convention (the camera looks
// down -z, image y down). Included, never compiled alone; the includer declares the camera
// buffer `cam[]` (CAM words per camera: c2w rows 0..11, fx fy cx cy 12..15, k1 k2 p1 p2
// 16..19, then as uint bits: width 20, height 21, first pixel 22).

const uint CAM = 24u;

vec2 distort(vec2 p, vec4 k) {
    float r2 = dot(p, p);
    float radial = 1.0 + k.x * r2 + k.y * r2 * r2;
    return vec2(p.x * radial + 2.0 * k.z * p.x * p.y + k.w * (r2 + 2.0 * p.x * p.x),
                p.y * radial + k.z * (r2 + 2.0 * p.y * p.y) + 2.0 * k.w * p.x * p.y);
}

vec2 undistort(vec2 d, vec4 k) {
    if (k == vec4(0.0)) return d;
    vec2 p = d;
    for (int it = 0; it < 10; ++it) {
        vec2 f = distort(p, k) - d;
        float h = 1e-4;
        vec2 jx = (distort(p + vec2(h, 0.0), k) - distort(p - vec2(h, 0.0), k)) / (2.0 * h);
        vec2 jy = (distort(p + vec2(0.0, h), k) - distort(p - vec2(0.0, h), k)) / (2.0 * h);
        float det = jx.x * jy.y - jy.x * jx.y;
        if (abs(det) < 1e-12) break;
        p -= vec2(jy.y * f.x - jy.x * f.y, -jx.y * f.x + jx.x * f.y) / det;
    }
    return p;
}

uint camera_width(uint c) { return floatBitsToUint(cam[c + 20u]); }
uint camera_height(uint c) { return floatBitsToUint(cam[c + 21u]); }
uint camera_first_pixel(uint c) { return floatBitsToUint(cam[c + 22u]); }
vec3 camera_origin(uint c) { return vec3(cam[c + 3u], cam[c + 7u], cam[c + 11u]); }

// The ray through continuous pixel coordinates `px` (centres at +0.5) of the camera at word
// `c`: its unit direction, and the factor that turns z-depth into distance along it.
vec3 camera_ray(uint c, vec2 px, out float z_to_distance) {
    vec2 d = vec2((px.x - cam[c + 14u]) / cam[c + 12u], (px.y - cam[c + 15u]) / cam[c + 13u]);
    vec2 u = undistort(d, vec4(cam[c + 16u], cam[c + 17u], cam[c + 18u], cam[c + 19u]));
    vec3 dc = vec3(u.x, -u.y, -1.0);
    z_to_distance = length(dc);
    dc /= z_to_distance;
    return vec3(cam[c + 0u] * dc.x + cam[c + 1u] * dc.y + cam[c + 2u] * dc.z,
                cam[c + 4u] * dc.x + cam[c + 5u] * dc.y + cam[c + 6u] * dc.z,
                cam[c + 8u] * dc.x + cam[c + 9u] * dc.y + cam[c + 10u] * dc.z);
}

// Where world point `p` appears in the camera at word `c` (continuous pixel coordinates,
// distortion applied): false behind the camera or outside the image.
bool camera_project(uint c, vec3 p, out vec2 uv) {
    vec3 q = p - camera_origin(c);
    vec3 k = vec3(cam[c + 0u] * q.x + cam[c + 4u] * q.y + cam[c + 8u] * q.z,
                  cam[c + 1u] * q.x + cam[c + 5u] * q.y + cam[c + 9u] * q.z,
                  cam[c + 2u] * q.x + cam[c + 6u] * q.y + cam[c + 10u] * q.z);
    float z = -k.z;
    uv = vec2(0.0);
    if (z <= 1e-9) return false;
    vec2 n = vec2(k.x / z, -k.y / z);
    vec4 dist = vec4(cam[c + 16u], cam[c + 17u], cam[c + 18u], cam[c + 19u]);
    vec2 d = dist == vec4(0.0) ? n : distort(n, dist);
    uv = vec2(cam[c + 12u] * d.x + cam[c + 14u], cam[c + 13u] * d.y + cam[c + 15u]);
    return uv.x >= 0.0 && uv.y >= 0.0 && uv.x < float(camera_width(c)) && uv.y < float(camera_height(c));
}

float srgb_to_linear(float c) {
    return c <= 0.04045 ? c / 12.92 : pow((c + 0.055) / 1.055, 2.4);
}

// An RGBA8 pixel, decoded to the compositing space (linear when `linear`).
vec3 decode_pixel(uint rgba, bool linear) {
    vec3 col = vec3(float(rgba & 255u), float((rgba >> 8u) & 255u), float((rgba >> 16u) & 255u)) / 255.0;
    if (linear) col = vec3(srgb_to_linear(col.r), srgb_to_linear(col.g), srgb_to_linear(col.b));
    return col;
}
