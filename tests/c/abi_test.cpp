// The C ABI from C++17, the way an automotive stack would wrap it: RAII handles, exceptions
// on the C++ side only (never across the boundary), a capturing lambda as progress callback.
//
// usage: abi_test_cpp SCENE_FILE OUT_DIR
#include "scatternerf.h"

#include <cmath>
#include <cstdio>
#include <cstring>
#include <functional>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "scene_file.h"

namespace snf {

struct Error : std::runtime_error {
    snf_status status;
    Error(snf_status s, const std::string &what)
        : std::runtime_error(what + ": " + snf_status_name(s) + ": " + snf_last_error()), status(s) {}
};

inline void check(snf_status s, const char *what) {
    if (s < 0) throw Error(s, what);
}

template <typename T> T sized() {
    T t{};
    t.struct_size = sizeof(T);
    return t;
}

using Engine = std::unique_ptr<snf_engine, decltype(&snf_engine_destroy)>;
using Scene = std::unique_ptr<snf_scene, decltype(&snf_scene_destroy)>;

inline Engine make_engine() {
    auto c = sized<snf_engine_config>();
    c.device_index = -1;
    c.flags = SNF_ENGINE_QUIET;
    snf_engine *e = nullptr;
    check(snf_engine_create(&c, &e), "snf_engine_create");
    return Engine(e, &snf_engine_destroy);
}

// Fits with a std::function progress callback; returns the status (OK or CANCELLED).
inline snf_status fit(snf_scene *s, uint32_t steps, const std::function<bool(const snf_progress &)> &on_progress) {
    auto o = sized<snf_fit_options>();
    o.steps = steps;
    o.progress = [](const snf_progress *p, void *user) -> int {
        return (*static_cast<const std::function<bool(const snf_progress &)> *>(user))(*p) ? 1 : 0;
    };
    o.user_data = const_cast<void *>(static_cast<const void *>(&on_progress));
    snf_status st = snf_scene_fit(s, &o, nullptr);
    check(st, "snf_scene_fit");
    return st;
}

} // namespace snf

static int failures = 0;
#define EXPECT(cond)                                                                  \
    do {                                                                              \
        if (!(cond)) {                                                                \
            std::fprintf(stderr, "FAIL %s:%d: %s\n", __FILE__, __LINE__, #cond);        \
            ++failures;                                                               \
        }                                                                             \
    } while (0)

int main(int argc, char **argv) {
    if (argc < 3) return 2;
    test_scene ts;
    if (!read_test_scene(argv[1], &ts)) return 2;
    const size_t px = size_t(ts.width) * ts.height;
    try {
        auto engine = snf::make_engine();
        auto dev = snf::sized<snf_device_info>();
        snf::check(snf_engine_get_device(engine.get(), &dev), "snf_engine_get_device");
        std::printf("device: %s (type %u)\n", dev.name, dev.kind);

        auto sc = snf::sized<snf_scene_config>();
        sc.max_frames = ts.frames;
        sc.max_width = ts.width;
        sc.max_height = ts.height;
        sc.medium = SNF_MEDIUM_HOMOGENEOUS;
        sc.rays_per_step = 256;
        sc.samples_per_ray = 16;
        sc.grid_levels = 6;
        sc.grid_log2_table = 12;
        sc.grid_max_resolution = 128;
        snf_scene *raw = nullptr;
        snf::check(snf_scene_create(engine.get(), &sc, nullptr, &raw), "snf_scene_create");
        snf::Scene scene(raw, &snf_scene_destroy);

        // Frames as BGR8 with padded rows and depth as uint16 millimetres, as camera stacks
        // often hold them; OpenCV-convention poses through the helper.
        const size_t stride = size_t(ts.width) * 3 + 16;
        std::vector<std::vector<uint8_t>> bgr(ts.frames, std::vector<uint8_t>(stride * ts.height));
        std::vector<std::vector<uint16_t>> mm(ts.frames, std::vector<uint16_t>(px));
        for (uint32_t i = 0; i < ts.frames; ++i) {
            const test_frame &t = ts.frame[i];
            for (uint32_t y = 0; y < ts.height; ++y)
                for (uint32_t x = 0; x < ts.width; ++x)
                    for (int c = 0; c < 3; ++c)
                        bgr[i][y * stride + x * 3 + c] = t.foggy[(size_t(y) * ts.width + x) * 3 + (2 - c)];
            for (size_t k = 0; k < px; ++k) mm[i][k] = uint16_t(std::lround(std::fmin(t.depth[k] * 1000.0, 65535.0)));
            auto f = snf::sized<snf_frame>();
            f.flags = t.holdout ? SNF_FRAME_HOLDOUT : 0u;
            f.camera = snf::sized<snf_camera>();
            f.camera.width = ts.width;
            f.camera.height = ts.height;
            f.camera.fx = t.fx;
            f.camera.fy = t.fy;
            f.camera.cx = t.cx;
            f.camera.cy = t.cy;
            double opencv[16];
            std::memcpy(opencv, t.pose, sizeof opencv);
            for (int r = 0; r < 4; ++r) {
                opencv[r * 4 + 1] = -opencv[r * 4 + 1];
                opencv[r * 4 + 2] = -opencv[r * 4 + 2];
            }
            snf::check(snf_pose_from_opencv(opencv, f.camera.pose), "snf_pose_from_opencv");
            for (int k = 0; k < 16; ++k) EXPECT(f.camera.pose[k] == t.pose[k]);
            f.image = snf_image{SNF_FORMAT_BGR8, ts.width, ts.height, 0, stride, bgr[i].data()};
            f.depth = snf_image{SNF_FORMAT_U16_MM, ts.width, ts.height, 0, 0, mm[i].data()};
            snf::check(snf_scene_add_frame(scene.get(), &f), "snf_scene_add_frame");
        }

        // An exception from the C++ side of a bad call, with the library's message.
        try {
            snf::check(snf_scene_add_frame(scene.get(), nullptr), "snf_scene_add_frame");
            EXPECT(!"a NULL frame must fail");
        } catch (const snf::Error &e) {
            EXPECT(e.status == SNF_ERROR_INVALID_ARGUMENT);
            EXPECT(std::string(e.what()).find("frame is NULL") != std::string::npos);
        }

        uint32_t calls = 0;
        double first = NAN, last = NAN;
        snf::fit(scene.get(), 150, [&](const snf_progress &p) {
            if (calls++ == 0) first = p.loss;
            last = p.loss;
            return false;
        });
        std::printf("fit: loss %.5f -> %.5f in %u callbacks\n", first, last, calls);
        EXPECT(calls == 15 && std::isfinite(last) && last < first);
        EXPECT(snf::fit(scene.get(), 150, [](const snf_progress &) { return true; }) == SNF_CANCELLED);

        auto fog = snf::sized<snf_fog_estimate>();
        snf::check(snf_scene_fog_estimate(scene.get(), &fog), "snf_scene_fog_estimate");
        std::printf("fog: sigma_p %.4f (truth %.4f), visibility %.1f m\n", fog.sigma_p, ts.sigma_p, fog.visibility);
        EXPECT(fog.medium == SNF_MEDIUM_HOMOGENEOUS && std::fabs(fog.sigma_p - ts.sigma_p) < 0.5 * ts.sigma_p);

        // RGBA8 and float outputs with strides; depth in uint16 mm.
        std::vector<uint8_t> rgba(px * 4);
        std::vector<float> foggy(px * 3);
        std::vector<uint16_t> depth(px);
        auto rq = snf::sized<snf_render_request>();
        rq.frame = 0;
        rq.fog_scale = 2.0f;
        rq.flags = SNF_RENDER_CLEAR_SCENE_ONLY; // a loaded scene has no frames: compare like with like
        auto ro = snf::sized<snf_render_output>();
        ro.dehazed = snf_image{SNF_FORMAT_RGBA8, ts.width, ts.height, 0, 0, rgba.data()};
        ro.foggy = snf_image{SNF_FORMAT_RGB_F32, ts.width, ts.height, 0, 0, foggy.data()};
        ro.depth = snf_image{SNF_FORMAT_U16_MM, ts.width, ts.height, 0, 0, depth.data()};
        snf::check(snf_scene_render(scene.get(), &rq, &ro), "snf_scene_render");
        bool alpha = true, finite = true;
        for (size_t k = 0; k < px; ++k) alpha &= rgba[k * 4 + 3] == 255;
        for (float v : foggy) finite &= std::isfinite(v) && v >= 0.0f && v <= 1.0f;
        EXPECT(alpha && finite);

        // Save to memory, load, render the same.
        size_t size = 0;
        snf::check(snf_scene_save_to_memory(scene.get(), nullptr, 0, &size), "size query");
        std::vector<uint8_t> blob(size);
        snf::check(snf_scene_save_to_memory(scene.get(), blob.data(), blob.size(), &size), "save");
        snf_scene *raw2 = nullptr;
        snf::check(snf_scene_load_from_memory(engine.get(), blob.data(), blob.size(), &raw2), "load");
        snf::Scene copy(raw2, &snf_scene_destroy);
        std::vector<uint8_t> rgba2(px * 4);
        auto ro2 = snf::sized<snf_render_output>();
        ro2.dehazed = snf_image{SNF_FORMAT_RGBA8, ts.width, ts.height, 0, 0, rgba2.data()};
        snf::check(snf_scene_render(copy.get(), &rq, &ro2), "render copy");
        EXPECT(rgba == rgba2);

        // One engine shared by two threads, each fitting and rendering its own scene at once.
        std::vector<snf_status> results(2, SNF_ERROR_INTERNAL);
        std::vector<std::thread> threads;
        for (int t = 0; t < 2; ++t) {
            threads.emplace_back([&, t] {
                snf_scene *own = nullptr;
                snf_status st = snf_scene_create(engine.get(), &sc, nullptr, &own);
                for (uint32_t i = 0; st == SNF_OK && i < ts.frames; ++i) {
                    auto f = snf::sized<snf_frame>();
                    f.camera = snf::sized<snf_camera>();
                    f.camera.width = ts.width;
                    f.camera.height = ts.height;
                    f.camera.fx = ts.frame[i].fx;
                    f.camera.fy = ts.frame[i].fy;
                    f.camera.cx = ts.frame[i].cx;
                    f.camera.cy = ts.frame[i].cy;
                    std::memcpy(f.camera.pose, ts.frame[i].pose, sizeof f.camera.pose);
                    f.image = snf_image{SNF_FORMAT_RGB8, ts.width, ts.height, 0, 0, ts.frame[i].foggy};
                    st = snf_scene_add_frame(own, &f);
                }
                auto o = snf::sized<snf_fit_options>();
                o.steps = 20;
                if (st == SNF_OK) st = snf_scene_fit(own, &o, nullptr);
                std::vector<uint8_t> out(px * 3);
                auto r = snf::sized<snf_render_output>();
                r.dehazed = snf_image{SNF_FORMAT_RGB8, ts.width, ts.height, 0, 0, out.data()};
                if (st == SNF_OK) st = snf_scene_render(own, &rq, &r);
                if (st != SNF_OK) std::fprintf(stderr, "thread %d: %s\n", t, snf_last_error());
                snf_scene_destroy(own);
                results[t] = st;
            });
        }
        for (auto &th : threads) th.join();
        EXPECT(results[0] == SNF_OK && results[1] == SNF_OK);
        uint32_t errors = 1, warnings = 1;
        snf::check(snf_engine_validation_messages(engine.get(), &errors, &warnings), "validation messages");
        std::printf("validation: %u errors, %u warnings\n", errors, warnings);
        EXPECT(errors == 0 && warnings == 0);
    } catch (const std::exception &e) {
        std::fprintf(stderr, "exception: %s\n", e.what());
        free_test_scene(&ts);
        return 1;
    }
    free_test_scene(&ts);
    if (failures) return 1;
    std::printf("all C++ checks passed\n");
    return 0;
}
