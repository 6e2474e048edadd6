/**
 * @file scatternerf.h
 * @brief C ABI of scatternerf: fit a foggy multi-view clip, render it dehazed, read the fog.
 *
 * C99 and C++ compatible. Link `libscatternerf.a` (plus `-lpthread -ldl -lm`) or
 * `libscatternerf.so`; the only run-time dependency is the Vulkan loader (libvulkan.so.1),
 * opened when the first engine is created.
 *
 * Conventions
 * - Every function that can fail returns an ::snf_status; on failure snf_last_error() holds a
 *   message naming the argument or field. Nothing is written to outputs on failure unless said.
 * - Structs passed in or out begin with `struct_size`: set it to `sizeof(the struct)`. A wrong
 *   size is ::SNF_ERROR_INVALID_ARGUMENT (so a library never reads past a caller's struct).
 * - Null handles or pointers, out-of-range values and mismatched sizes are
 *   ::SNF_ERROR_INVALID_ARGUMENT, never undefined behaviour. A Rust panic inside the library is
 *   caught at the boundary and returned as ::SNF_ERROR_INTERNAL.
 * - Units: pose translations and depth are in one unit (metres for metric captures); sigma_p is
 *   per that unit and visibility in it. Colours are sRGB-encoded values, as image files hold them.
 *
 * Memory
 * - A scene's device memory is all allocated by snf_scene_create(), sized from its config
 *   (maximum frame count and resolution); snf_scene_plan() itemises it before anything is
 *   allocated. Nothing after it allocates device memory or creates a Vulkan object (see
 *   snf_counters_get()): adding frames, fitting, rendering, dehazing, reading the fog and saving
 *   run programs that snf_scene_create() recorded, for every medium model its buffers hold.
 * - Frames added are copied (host memory: 12 bytes per pixel, 4 more with depth), so the
 *   caller's buffers may be freed after snf_scene_add_frame() returns.
 *
 * Thread safety
 * - snf_version(), snf_version_string(), snf_status_name(), snf_pose_from_opencv(),
 *   snf_counters_get(), snf_device_count() and snf_device_get_info(): any thread, any time.
 * - An ::snf_engine may be shared by threads: creating scenes on it and using different scenes
 *   of it from different threads at the same time is safe (its queue and pipeline cache are
 *   locked inside).
 * - An ::snf_scene is used by one thread at a time (it may move between threads). Do not call
 *   into the scene being fitted from its own progress callback.
 * - snf_last_error() is per thread.
 */
#ifndef SCATTERNERF_H
#define SCATTERNERF_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/** @name Version (of this header; compare with snf_version() at run time) */
/**@{*/
#define SNF_VERSION_MAJOR 0
#define SNF_VERSION_MINOR 3
#define SNF_VERSION_PATCH 0
/** Packed as (major << 16) | (minor << 8) | patch. */
#define SNF_VERSION ((SNF_VERSION_MAJOR << 16) | (SNF_VERSION_MINOR << 8) | SNF_VERSION_PATCH)
/**@}*/

/** Result of a call: ::SNF_OK, ::SNF_CANCELLED, or a negative error. */
typedef int32_t snf_status;

/** @name Status codes */
/**@{*/
#define SNF_OK 0                          /**< Success. */
#define SNF_CANCELLED 1                   /**< The progress callback cancelled; the scene holds the state reached and can render. */
#define SNF_ERROR_INVALID_ARGUMENT (-1)   /**< Null pointer, wrong struct_size, out-of-range value, bad pose, wrong image size. */
#define SNF_ERROR_OUT_OF_BUDGET (-2)      /**< The scene's footprint exceeds its memory budget (or the device's limits). */
#define SNF_ERROR_BUFFER_TOO_SMALL (-3)   /**< An output buffer is too small; the size needed is reported. */
#define SNF_ERROR_DATA (-4)               /**< Input data cannot be used (e.g. a corrupt saved scene, no training frame). */
#define SNF_ERROR_IO (-5)                 /**< A file could not be read or written. */
#define SNF_ERROR_DEVICE (-6)             /**< A Vulkan call failed, or the device lacks something required. */
#define SNF_ERROR_DEVICE_LOST (-7)        /**< The device was lost; destroy the scene and engine. */
#define SNF_ERROR_NO_DEVICE (-8)          /**< No Vulkan loader or no matching device. */
#define SNF_ERROR_INTERNAL (-9)           /**< A bug in the library (a caught panic); the message says where. */
#define SNF_ERROR_STATE (-10)             /**< A call the scene's state does not allow: render, save or read the fog before a fit; add or fit frames of a loaded scene. */
#define SNF_ERROR_DIVERGED (-11)          /**< The fit diverged: every step's gradients were non-finite (the parameters are the last finite ones); lower the learning rate. */
/**@}*/

/** @name Library */
/**@{*/
/** Version of the library, packed as ::SNF_VERSION. */
uint32_t snf_version(void);
/** Version of the library as "major.minor.patch" (static storage). */
const char *snf_version_string(void);
/** The last error message of the calling thread ("" when the last call succeeded). Valid until
 *  the thread's next call into the library. */
const char *snf_last_error(void);
/** Name of a status code, e.g. "SNF_ERROR_INVALID_ARGUMENT" (static storage). */
const char *snf_status_name(snf_status status);

/** Process-wide counters, for proving that a phase allocates nothing. */
typedef struct snf_counters {
    uint32_t struct_size;    /**< sizeof(snf_counters). */
    uint32_t reserved;       /**< Zero. */
    uint64_t vulkan_objects; /**< Vulkan objects and device memory allocations created so far. */
    uint64_t device_buffers; /**< Device buffers allocated so far (only scene creation adds to it). */
} snf_counters;
/** Reads the process-wide counters. */
snf_status snf_counters_get(snf_counters *out);
/**@}*/

/** @name Devices and engines */
/**@{*/
/** Device type, as Vulkan reports it. */
#define SNF_DEVICE_OTHER 0
#define SNF_DEVICE_INTEGRATED_GPU 1
#define SNF_DEVICE_DISCRETE_GPU 2
#define SNF_DEVICE_VIRTUAL_GPU 3
#define SNF_DEVICE_CPU 4

/** One Vulkan device. */
typedef struct snf_device_info {
    uint32_t struct_size; /**< sizeof(snf_device_info). */
    uint32_t kind;        /**< SNF_DEVICE_*. */
    char name[256];       /**< NUL-terminated device name. */
} snf_device_info;

/** Number of Vulkan devices the loader reports. */
snf_status snf_device_count(uint32_t *count);
/** Describes device `index` (0 .. count-1). */
snf_status snf_device_get_info(uint32_t index, snf_device_info *info);

/** Opaque engine: a Vulkan device and its compiled kernels. */
typedef struct snf_engine snf_engine;

/** Enable the Khronos validation layer and count its messages (for tests; slow). */
#define SNF_ENGINE_VALIDATION 1u
/** Print nothing (the engine otherwise logs its device on stderr once). */
#define SNF_ENGINE_QUIET 2u

/** How to create an engine. */
typedef struct snf_engine_config {
    uint32_t struct_size;    /**< sizeof(snf_engine_config). */
    int32_t device_index;    /**< Device to use, or -1: discrete > integrated > virtual > CPU. */
    const char *device_name; /**< Or NULL; else the first device whose name contains this. */
    uint32_t flags;          /**< SNF_ENGINE_* bits. */
    uint32_t reserved;       /**< Zero. */
} snf_engine_config;

/** Creates an engine. `config` may be NULL (best device, no flags). The environment variable
 *  SNF_DEVICE (index or name) overrides the choice when device_index is -1 and device_name
 *  NULL. */
snf_status snf_engine_create(const snf_engine_config *config, snf_engine **engine);
/** The engine's device name and type. */
snf_status snf_engine_get_device(const snf_engine *engine, snf_device_info *info);
/** Messages counted by the validation layer so far (zero without ::SNF_ENGINE_VALIDATION). */
snf_status snf_engine_validation_messages(const snf_engine *engine, uint32_t *errors, uint32_t *warnings);
/** Releases the caller's engine handle. Scenes made on it keep the device alive until they are
 *  destroyed, so the order of destruction does not matter. NULL is ignored. */
void snf_engine_destroy(snf_engine *engine);
/**@}*/

/** @name Scenes: creation and footprint */
/**@{*/
/** Medium model. */
#define SNF_MEDIUM_AUTO 0        /**< Chosen from the frames' multi-view fog estimate at the first fit (see snf_fog_estimate::medium); frames without depth get a depth read from their haze where the fog measured on a warm-up's geometry is thick enough (optical depth 0.2 across the scene's radius) and agrees with one homogeneous fog measured on it (0.85-2x); otherwise no medium. */
#define SNF_MEDIUM_NONE 1        /**< Plain NeRF, no fog. */
#define SNF_MEDIUM_HOMOGENEOUS 2 /**< One sigma_p and airlight (Koschmieder). */
#define SNF_MEDIUM_FIELD 3       /**< Spatially varying sigma_p(x) and airlight c_p(x) (a coarse grid). */

/** Compositing space: which values the fog is mixed into. Camera frames: LINEAR (fog
 *  attenuates radiance, and a camera's tone curve is close to the sRGB curve decoding undoes).
 *  DISPLAY for frames whose fog was added to the encoded values (as the paper's code and many
 *  synthetic foggy datasets do). Measured (README, "Which compositing space"): the wrong choice
 *  moves sigma_p 20-30% off and costs 0.7-2.4 dB of dehazed PSNR; the command line decides from
 *  the data (which model explains the colour change with distance across views), the C ABI
 *  takes the caller's choice, fixed at creation. */
#define SNF_COMPOSITE_LINEAR 0  /**< Decode sRGB, composite radiance (physically right; default). */
#define SNF_COMPOSITE_DISPLAY 1 /**< Composite encoded values (as the paper's code). */

/** A full scene (max_frames) takes a new frame in place of its oldest: a ring of the newest
 *  frames in the scene's fixed memory, for a stream. Frame indices stay in age order: 0 is the
 *  oldest frame held, snf_scene_frame_count() - 1 the newest (the one just added), so an index
 *  names another frame after each add to a full ring. Adding a held-out frame that would
 *  leave no training frame is ::SNF_ERROR_INVALID_ARGUMENT. */
#define SNF_SCENE_RING 1u
/** The same seed, input and device give the same bits, run after run (and process after
 *  process): the hash grid's and the field medium's gradients are summed in 64-bit fixed
 *  point (2^-36 resolution) instead of float atomics, whose order varies. Costs 8 bytes of
 *  device memory per parameter (the footprint's field.grads_fixed) and a pass per step;
 *  needs a device with 64-bit integer atomics (else ::SNF_ERROR_INVALID_ARGUMENT at
 *  creation). Without it, two runs differ by float rounding (about 1 LSB on some pixels). */
#define SNF_SCENE_DETERMINISTIC 2u

/** How to create a scene. Zero fields take the default written beside them. When the
 *  footprint exceeds `memory_budget` and `grid_levels`, `grid_log2_table` and `rays_per_step`
 *  are all left at 0, the default capacity is reduced until it fits (the hash table down to
 *  2^12 entries a level, then the rays per step down to 256; the footprint shows the result);
 *  a capacity the caller chose is honoured or refused with ::SNF_ERROR_OUT_OF_BUDGET. Under
 *  ::SNF_MEDIUM_AUTO the buffers are planned for the largest medium model.
 *
 *  Camera-resolution clips are fitted at an integer downscale (`downscale`): frames are added
 *  at their own size (up to max_width x max_height), shrunk on the host by a box filter, and
 *  every output of snf_scene_render() comes back at the size sent (the fitted depth and
 *  transmission upsampled guided by the frame's own colours, the dehazed frame given back the
 *  detail the downscale removed; see the README, "Camera-resolution frames"). The default
 *  picks the smallest factor that brings max_frames x max_width x max_height to
 *  ::SNF_MAX_FITTED_PIXELS, as the `scatternerf fit` command line does: 30 frames of 1920x1080
 *  are fitted at 1/8 (240x135), frames of up to 1048576 pixels in all at 1/1. The host keeps
 *  each added frame as given, 12 bytes a pixel (30 frames of 1920x1080: 746 MB), beside the
 *  fitted copy. A saved scene keeps each camera's size as added: loaded, it renders them at
 *  that size (guided by its own render, the frames not being saved).
 *
 *  Frame storage on the device is 8 bytes per fitted pixel of capacity (max_frames x
 *  (max_width / downscale) x (max_height / downscale): RGBA8 and a float depth, `data.pixels`
 *  and `data.depth` in the footprint), each in one storage buffer, so each must also fit the
 *  device's maxStorageBufferRange (128 MiB on many GPUs and on lavapipe: 33.5 M fitted pixels,
 *  e.g. 16 frames of 1920x1080 at downscale 1), or creation fails with
 *  ::SNF_ERROR_OUT_OF_BUDGET naming the buffer. */
typedef struct snf_scene_config {
    uint32_t struct_size;     /**< sizeof(snf_scene_config). */
    uint32_t max_frames;      /**< Frames the scene can hold (required, >= 1). */
    uint32_t max_width;       /**< Largest frame width, pixels (required). */
    uint32_t max_height;      /**< Largest frame height, pixels (required). */
    uint64_t memory_budget;   /**< Device memory budget, bytes (0: 512 MiB). */
    uint32_t medium;          /**< SNF_MEDIUM_* (0: auto). */
    uint32_t composite;       /**< SNF_COMPOSITE_* (0: linear). */
    uint32_t rays_per_step;   /**< Rays per step, a multiple of 64 (0: 1024). */
    uint32_t samples_per_ray; /**< Samples per ray, 2..256 (0: 48). */
    uint32_t lr_decay_steps;  /**< Steps over which the learning rate decays 1e-2 -> 1e-3 in a fit call without a time limit (0: 600); a call with `time_limit_s` holds 1e-2 for the first 80% of its time and decays to 1e-3 at its end (or at its `steps`, if they end first). A later call never raises the rate. */
    uint32_t grid_levels;     /**< Hash-grid levels, 1..16 (0: 12). */
    uint32_t grid_log2_table; /**< log2 of each level's table size, 10..22 (0: 15). */
    uint32_t grid_max_resolution; /**< Finest grid resolution, cells per axis (0: 512). */
    uint32_t mlp_width;       /**< Hidden width of the MLPs: 16, 32, 64 or 128 (0: 32). */
    uint32_t flags;           /**< SNF_SCENE_* bits (0: none). */
    uint64_t seed;            /**< Seed of initialisation and pixel choice (0: 1). */
    uint32_t downscale;       /**< Integer factor frames are fitted at, 1..min(max_width, max_height) (0: the smallest that brings the capacity to ::SNF_MAX_FITTED_PIXELS; 1: as given). */
    uint32_t reserved;        /**< Zero. */
} snf_scene_config;

/** Fitted pixels of capacity (all frames together) the default downscale brings a scene to:
 *  a fit of minutes samples far fewer rays, and each fitted pixel costs render time. */
#define SNF_MAX_FITTED_PIXELS 1048576u

/** Most items an itemised footprint lists. */
#define SNF_FOOTPRINT_MAX_ITEMS 48

/** One device buffer of a scene. */
typedef struct snf_footprint_item {
    char name[40];  /**< NUL-terminated, e.g. "data.pixels". */
    uint64_t bytes; /**< Size as allocated (rounded up to 256). */
} snf_footprint_item;

/** The itemised device-memory footprint of a scene. */
typedef struct snf_footprint {
    uint32_t struct_size;  /**< sizeof(snf_footprint). */
    uint32_t item_count;   /**< Items filled (all of them; at most ::SNF_FOOTPRINT_MAX_ITEMS). */
    uint64_t total_bytes;  /**< Sum of the items. */
    uint64_t budget_bytes; /**< The budget it was checked against. */
    snf_footprint_item items[SNF_FOOTPRINT_MAX_ITEMS]; /**< The buffers. */
} snf_footprint;

/** Opaque scene: frames, the fitted fields and their device memory. */
typedef struct snf_scene snf_scene;

/** Itemises the device memory a scene of `config` would take, allocating nothing. Returns
 *  ::SNF_ERROR_OUT_OF_BUDGET (with `footprint` filled) when it does not fit the budget or the
 *  device's limits. */
snf_status snf_scene_plan(const snf_engine *engine, const snf_scene_config *config, snf_footprint *footprint);
/** Creates a scene, allocating all of its device memory. `footprint` may be NULL; else it is
 *  filled (also on ::SNF_ERROR_OUT_OF_BUDGET). */
snf_status snf_scene_create(snf_engine *engine, const snf_scene_config *config, snf_footprint *footprint,
                            snf_scene **scene);
/** Destroys a scene. NULL is ignored. */
void snf_scene_destroy(snf_scene *scene);
/** Frames added (or cameras of a loaded scene). */
snf_status snf_scene_frame_count(const snf_scene *scene, uint32_t *count);
/**@}*/

/** @name Frames */
/**@{*/
/** Pixel formats. Colour formats are sRGB-encoded; RGB_F32 holds encoded values in [0, 1]. */
#define SNF_FORMAT_RGB8 1
#define SNF_FORMAT_RGBA8 2 /**< Alpha ignored on input, 255 on output. */
#define SNF_FORMAT_BGR8 3
#define SNF_FORMAT_RGB_F32 4
/** One float per pixel: depth in scene units (metres) or transmission in [0, 1]. On input,
 *  depth <= 0 or non-finite marks a hole (no depth there). */
#define SNF_FORMAT_F32 16
/** Depth in millimetres, uint16; 0 marks a hole on input, out-of-range saturates on output. */
#define SNF_FORMAT_U16_MM 17

/** A view of caller memory holding one image. */
typedef struct snf_image {
    uint32_t format;   /**< SNF_FORMAT_*. */
    uint32_t width;    /**< Pixels. */
    uint32_t height;   /**< Pixels. */
    uint32_t reserved; /**< Zero. */
    size_t row_stride; /**< Bytes from one row to the next (0: tightly packed). */
    void *data;        /**< First pixel of the top row; NULL = none / not wanted. */
} snf_image;

/** A pinhole camera with optional OPENCV distortion (k1, k2, p1, p2; zeros = none). */
typedef struct snf_camera {
    uint32_t struct_size; /**< sizeof(snf_camera). */
    uint32_t width;       /**< Image width, pixels. */
    uint32_t height;      /**< Image height, pixels. */
    uint32_t reserved;    /**< Zero. */
    double fx, fy;        /**< Focal lengths, pixels. */
    double cx, cy;        /**< Principal point, pixels (pixel centres at +0.5). */
    double k1, k2, p1, p2; /**< OPENCV distortion. */
    /** Camera-to-world, row-major 4x4, OpenGL convention (x right, y up, looking down -z),
     *  rigid (orthonormal rotation), last row 0 0 0 1. See snf_pose_from_opencv(). */
    double pose[16];
} snf_camera;

/** Converts a camera-to-world pose in the OpenCV convention (x right, y down, looking down +z)
 *  to the OpenGL one this library takes: flips the camera's y and z axes. In place is fine. */
snf_status snf_pose_from_opencv(const double opencv_c2w[16], double opengl_c2w[16]);

/** The frame is held out: not fitted, rendered for evaluation. */
#define SNF_FRAME_HOLDOUT 1u

/** One frame to add. */
typedef struct snf_frame {
    uint32_t struct_size; /**< sizeof(snf_frame). */
    uint32_t flags;       /**< SNF_FRAME_* bits. */
    snf_camera camera;    /**< Its camera (camera.struct_size set too). */
    snf_image image;      /**< Colour: RGB8, RGBA8, BGR8 or RGB_F32, camera-sized. */
    snf_image depth;      /**< Optional z-depth (along the camera axis): F32 or U16_MM; data NULL = none. */
} snf_frame;

/** Adds a frame (copied). Non-finite colours are ::SNF_ERROR_INVALID_ARGUMENT naming the pixel;
 *  non-finite or non-positive depth values are holes. A frame added after a fit joins it: it
 *  renders (and its `dehazed` output is the frame seen through the fitted fog) at once, without
 *  refitting, and the next snf_scene_fit continues from the fitted state (the parameters, the
 *  optimiser, the medium and the scene's normalisation stay). Only the new frame is uploaded
 *  (one recorded program: no device memory and no Vulkan object is created). A full scene
 *  (max_frames) drops its oldest frame for it when created with ::SNF_SCENE_RING, and is
 *  ::SNF_ERROR_INVALID_ARGUMENT otherwise; a loaded scene is ::SNF_ERROR_STATE. */
snf_status snf_scene_add_frame(snf_scene *scene, const snf_frame *frame);
/**@}*/

/** @name Fitting */
/**@{*/
/** Progress of a fit, after every submit of steps. */
typedef struct snf_progress {
    uint32_t step;  /**< Optimiser steps applied in all. */
    uint32_t steps; /**< Step the call runs to (UINT32_MAX: time-limited only). */
    double loss;    /**< Mean loss of the last batch. */
    double psnr;    /**< PSNR (dB) of the last batch's foggy render against its pixels. */
    double seconds; /**< Seconds since the call started. */
    uint32_t skipped; /**< Steps skipped for non-finite gradients. */
    uint32_t reserved;
} snf_progress;

/** Called after every submit (a submit runs 10 steps; the last steps of a step budget run one
 *  per submit, so that the budget holds exactly), the submits of a first fit's warm-up on
 *  frames without depth included; return nonzero to cancel, which stops the fit after that
 *  submit (a cancel latency of at most 10 steps; a cancel during the warm-up still measures the
 *  fog on its geometry, at most 2^17 rendered pixels: about 18 s for instant-ngp's fox on
 *  lavapipe, and runs one submit of the fit; the warm-up's progress has `steps` 60). Must not throw or longjmp. */
typedef int (*snf_progress_fn)(const snf_progress *progress, void *user_data);

/** How long to fit. At least one of steps and time_limit_s must be nonzero. */
typedef struct snf_fit_options {
    uint32_t struct_size;     /**< sizeof(snf_fit_options). */
    uint32_t steps;           /**< Steps to run in this call (0: until the time limit). */
    double time_limit_s;      /**< Stop after this many seconds from the call (0: none), the learning rate's schedule running over them (::snf_scene_config's `lr_decay_steps`); a first fit's preparation is inside them (for frames without depth, a 60-step warm-up fit and the fog measured on its geometry, which run in whole however short the budget: at least one submit of the fit follows). */
    snf_progress_fn progress; /**< Or NULL. */
    void *user_data;          /**< Passed to progress. */
} snf_fit_options;

/** What a fit call did. */
typedef struct snf_fit_result {
    uint32_t struct_size;  /**< sizeof(snf_fit_result). */
    uint32_t steps;        /**< Optimiser steps applied in all. */
    uint32_t skipped;      /**< Non-finite steps skipped (and not applied) in all. */
    uint32_t cancelled;    /**< 1 when the callback cancelled. */
    double seconds;        /**< Seconds of this call. */
    double loss;           /**< Last batch loss. */
    double psnr;           /**< Last batch PSNR, dB. */
} snf_fit_result;

/** Fits the scene to its frames (the first call initialises from the data: dark-channel
 *  airlight, multi-view fog estimate, the medium under ::SNF_MEDIUM_AUTO; later calls, also
 *  after frames were added, continue). A homogeneous fog that could not start from a multi-view
 *  measurement (::SNF_MEDIUM_HOMOGENEOUS asked for on frames without depth) is measured on the
 *  geometry of the first 60 steps and held there for 60 more; the fit alone does not move it
 *  far from where it starts. Held-out frames (::SNF_FRAME_HOLDOUT) are never fitted
 *  and do not feed the fog estimates; their camera positions and depth do enter the scene's
 *  normalisation (its centre and radius) at the first fit, and they take a frame slot (in a
 *  ::SNF_SCENE_RING, a ring slot, dropped in turn like any other frame). The normalisation is
 *  fixed by the frames present at the first fit: frames streamed in later keep it, so a
 *  camera that drives far beyond the first frames' extent is fitted in the contracted far
 *  field (coarser). `steps` are run exactly (0: until `time_limit_s`). Returns
 *  ::SNF_CANCELLED when the callback cancelled, ::SNF_ERROR_DATA without a training frame,
 *  ::SNF_ERROR_STATE for a loaded scene (it holds no frames), ::SNF_ERROR_DIVERGED when every
 *  step turns non-finite. `result` may be NULL. */
snf_status snf_scene_fit(snf_scene *scene, const snf_fit_options *options, snf_fit_result *result);
/**@}*/

/** @name Rendering and the fog */
/**@{*/
/** Render flag: `dehazed` is the fitted clear scene alone, even for an added frame. */
#define SNF_RENDER_CLEAR_SCENE_ONLY 1u

/** What to render. */
typedef struct snf_render_request {
    uint32_t struct_size;     /**< sizeof(snf_render_request). */
    int32_t frame;            /**< Index of an added (or loaded) frame, or -1 to use `camera`. */
    const snf_camera *camera; /**< A new camera (at most the scene's maximum size) when frame is -1. */
    float fog_scale;          /**< Medium scale for `foggy`: 1 = as fitted, 0 = none, 2 = twice as dense. */
    uint32_t flags;           /**< SNF_RENDER_* bits. */
} snf_render_request;

/** Where to render: any image with data NULL is skipped. Each must be camera-sized. */
typedef struct snf_render_output {
    uint32_t struct_size;   /**< sizeof(snf_render_output). */
    uint32_t reserved;      /**< Zero. */
    /** The clear scene, a colour format. For an added frame: the frame itself dehazed. Each
     *  pixel with measured depth is fused from every frame that sees its surface (each
     *  observation inverted through its own path: the homogeneous fog, or with the FIELD
     *  medium the transmission that frame's render saw; occlusion-tested against that frame's
     *  depth, weighted by the inverse of its variance, with the fitted clear scene as one more
     *  estimate, each left out where it disagrees with the frame's own); the homogeneous fog
     *  (sigma_p, with its standard error), the pixel noise, misregistration and render error of
     *  those variances are measured on up to 4 frames with depth and every frame that sees
     *  their surfaces (the fog by the profile likelihood of the pairs of views of one point,
     *  with the airlight: 0.0-3.1% off the truth on generated streets where the
     *  fitted sigma_p was 0.5-5.8% off, and it is the fog and airlight the fusion inverts
     *  through; the fitted ones stay in ::snf_fog_estimate) before the first dehazed output after a fit and
     *  again every 50 training steps (up
     *  to 4 more frame renders, and the frame's own once more). Frames without depth whose
     *  depth AUTO read from their haze (that depth trains the fit; it is not a measurement)
     *  are fused the same way wherever the fitted surface is seen through the fog with a
     *  transmission of at least 0.1, the fitted surface standing in for the measured one.
     *  Other pixels invert the frame's own observation where the fog
     *  lets the surface through and lean on the fitted clear scene where it hides it. Every
     *  fused pixel (and in a homogeneous fog every other one too) is then moved toward the
     *  frame's own pixel where it departs from it by no more than its stated noise (deep in the fog: the frame as it is
     *  there, its exact input values); with no
     *  medium fitted (SNF_MEDIUM_NONE, also what AUTO chooses without evidence of fog) the
     *  frame is returned exactly as it is. A dehazed output renders first every frame whose
     *  surface the fusion has not seen yet (a frame added, or every frame after the first fit)
     *  or saw more than 50 training steps ago, then the frame itself at the current fit; so
     *  the first after a long fit renders every frame once, and one after a short fit (a
     *  stream's few steps per frame) only a few; at fog_scale 1 the frame's own render is
     *  shared with `foggy`, `depth` and `transmission`.
     *  For a new camera or a loaded scene, or with
     *  ::SNF_RENDER_CLEAR_SCENE_ONLY: the fitted clear scene rendered alone. */
    snf_image dehazed;
    snf_image foggy;        /**< The scene in fog at fog_scale: a colour format. */
    snf_image depth;        /**< z-depth: F32 (scene units) or U16_MM. */
    snf_image transmission; /**< Transmission of the medium to the surface: F32. */
} snf_render_output;

/** Renders into caller buffers (::SNF_ERROR_STATE before any fit). */
snf_status snf_scene_render(snf_scene *scene, const snf_render_request *request, snf_render_output *output);

/** The fitted fog, in the input's units and colour encoding. */
typedef struct snf_fog_estimate {
    uint32_t struct_size; /**< sizeof(snf_fog_estimate). */
    uint32_t medium;      /**< SNF_MEDIUM_* fitted (never AUTO). */
    double sigma_p;       /**< Extinction, 1/unit (for FIELD: at the centre of the cameras). */
    double airlight[3];   /**< Airlight, sRGB-encoded RGB in [0, 1]. */
    double visibility;    /**< Meteorological visibility 3 / sigma_p, units (INFINITY without fog). */
    /** The fog measured from the data (multi-view Koschmieder, 1/unit): on the sensor's depth at
     *  the start, on the fitted geometry after the warm-up when the fit could not start from it;
     *  for frames without depth under ::SNF_MEDIUM_AUTO the fog measured on the depth read from
     *  their haze, or on the warm-up's fitted geometry when none is modelled (`medium` NONE,
     *  `sigma_p` 0). NAN when none could be made
     *  (a loaded scene, too little parallax). */
    double sigma_measured;
    /** NUL-terminated: how the medium was chosen and the fog measured, and why, with the
     *  numbers (truncated to fit). */
    char reason[512];
    /** The fog the dehazed output inverts through: measured at the first dehazed render after
     *  a fit, on pairs of frames that see one surface point of the sensor's depth (frames
     *  without depth whose depth was read from their haze: of the fitted surfaces) from two
     *  distances. Its extinction (1/unit) at height dehaze_base along dehaze_up. NAN before
     *  that render, for a loaded scene, with no medium (frames without depth whose haze was
     *  not read as depth among them), and for FIELD where the fitted field's own transmissions
     *  explained the frames better (the output then goes through those). On the generated
     *  streets without depth (60 s) it was 5-18% off in light fog where the fitted sigma_p
     *  was 36-44% off. */
    double dehaze_sigma_p;
    /** Its relative standard error (NAN with dehaze_sigma_p). */
    double dehaze_sigma_rel_std;
    /** Ground fog: the scale height H (units) over which the extinction falls by e upwards;
     *  INFINITY for a homogeneous fog (NAN with dehaze_sigma_p). At a point x the extinction
     *  is dehaze_sigma_p * exp(-(dot(dehaze_up, x) - dehaze_base) / H). */
    double dehaze_scale_height;
    /** Ground fog: the unit up axis (the cameras' mean, world coordinates); 0 otherwise. */
    double dehaze_up[3];
    /** Ground fog: the height along dehaze_up (the cameras' mean) where the extinction is
     *  dehaze_sigma_p; 0 otherwise. */
    double dehaze_base;
    /** The airlight the dehazed output inverts through, sRGB-encoded like `airlight`: measured
     *  with dehaze_sigma_p (homogeneous or ground fog) on the same pairs of views (a point seen
     *  from two distances extrapolates to it at zero transmission), from the fitted one as a
     *  prior; NAN with dehaze_sigma_p. */
    double dehaze_airlight[3];
} snf_fog_estimate;

/** Reads the fog estimate (::SNF_ERROR_STATE before any fit). */
snf_status snf_scene_fog_estimate(snf_scene *scene, snf_fog_estimate *fog);
/**@}*/

/** @name Saving and loading (versioned, checksummed format; corrupt input is an error) */
/**@{*/
/** Saves the fitted scene to a file, atomically: a temporary file in the same folder is
 *  written, flushed to disk and renamed over @p path, so a crash or kill during the save leaves
 *  the previous file whole. */
snf_status snf_scene_save(snf_scene *scene, const char *path);
/** Saves to caller memory. With buffer NULL or capacity too small, returns
 *  ::SNF_ERROR_BUFFER_TOO_SMALL (buffer NULL: ::SNF_OK) and sets *size to the bytes needed. */
snf_status snf_scene_save_to_memory(snf_scene *scene, void *buffer, size_t capacity, size_t *size);
/** Loads a saved scene (a regular file, read into memory; checksum, version and every field
 *  are checked, and camera names are reduced to [A-Za-z0-9._-]: a corrupt or forged file is
 *  ::SNF_ERROR_DATA, never a crash). It renders its cameras (by index) and
 *  new ones, and reports its fog; it holds no frames, so it cannot be fitted further. Its
 *  device memory is what rendering needs alone: no gradient, optimiser or backward-pass
 *  buffers and one camera's worth of per-pixel room (the default config on 10 frames of
 *  64x40: 43.6 MiB against the fitted scene's 93.1). Saving a loaded scene writes what was
 *  loaded. */
snf_status snf_scene_load(snf_engine *engine, const char *path, snf_scene **scene);
/** Loads a saved scene from memory (the buffer may be freed after the call). */
snf_status snf_scene_load_from_memory(snf_engine *engine, const void *data, size_t size, snf_scene **scene);
/**@}*/

#ifdef __cplusplus
} /* extern "C" */
#endif

#endif /* SCATTERNERF_H */
