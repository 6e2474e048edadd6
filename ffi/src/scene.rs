//! Scenes: creation with a fixed footprint, frames from caller memory, fitting with progress and
//! cancellation, rendering into caller buffers, the fog estimate, saving and loading.

use crate::engine::{engine_ref, SnfEngine};
use crate::pixels::{self, Writer, COLOR_FORMATS, SNF_FORMAT_F32, SNF_FORMAT_U16_MM};
use crate::status::*;
use crate::types::*;
use scatternerf::data::camera::{check_pose, Distortion, Intrinsics, Pose};
use scatternerf::data::color::ColorSpace;
use scatternerf::data::{Frame, Split};
use scatternerf::fit::gpu_scene::Capacity;
use scatternerf::fit::{
    fitted_downscale, BudgetPolicy, Control, FitConfig, Medium, SavedScene, Session, Target, MAX_FITTED_PIXELS,
};
use scatternerf::gpu::{Context, MemoryPlan};
use scatternerf::model::MediumKind;
use scatternerf::render::codec;
use std::ffi::{c_char, c_void, CStr};
use std::sync::Arc;

/// Medium: chosen from the data.
pub const SNF_MEDIUM_AUTO: u32 = 0;
/// Medium: none.
pub const SNF_MEDIUM_NONE: u32 = 1;
/// Medium: homogeneous.
pub const SNF_MEDIUM_HOMOGENEOUS: u32 = 2;
/// Medium: spatially varying.
pub const SNF_MEDIUM_FIELD: u32 = 3;
/// Frame flag: held out.
pub const SNF_FRAME_HOLDOUT: u32 = 1;
/// `SNF_SCENE_RING`: a full scene drops its oldest frame for a new one.
pub const SNF_SCENE_RING: u32 = 1;
/// `SNF_SCENE_DETERMINISTIC`: the same seed and input give the same bits.
pub const SNF_SCENE_DETERMINISTIC: u32 = 2;
/// Render flag: the clear scene alone.
pub const SNF_RENDER_CLEAR_SCENE_ONLY: u32 = 1;

fn medium_code(m: MediumKind) -> u32 {
    match m {
        MediumKind::None => SNF_MEDIUM_NONE,
        MediumKind::Homogeneous => SNF_MEDIUM_HOMOGENEOUS,
        MediumKind::Field => SNF_MEDIUM_FIELD,
    }
}

/// Opaque scene handle: a thin adapter over the engine's [`Session`]. Field order is drop
/// order: the session before the context.
pub struct SnfScene {
    session: Session,
    /// Frames added so far (their names: a ring reuses slots, not names).
    frames_added: u64,
    _ctx: Arc<Context>,
}

/// The scene behind a handle.
///
/// # Safety
/// `scene` is null or a live handle from `snf_scene_create` / `snf_scene_load*`.
unsafe fn scene_mut<'a>(scene: *mut SnfScene) -> Outcome<&'a mut SnfScene> {
    if scene.is_null() {
        return Err(invalid("scene is NULL"));
    }
    // SAFETY: a live handle used by one thread at a time, per the contract.
    Ok(unsafe { &mut *scene })
}

/// What a scene config asks for, defaults applied.
struct Asked {
    config: FitConfig,
    /// The device capacity: the frames at the fitted size.
    capacity: Capacity,
    medium: Medium,
    policy: BudgetPolicy,
    /// Frames are fitted shrunk by this factor.
    downscale: u32,
}

/// The fitting configuration and capacity a scene config asks for, defaults applied.
fn fit_config(c: &snf_scene_config) -> Outcome<Asked> {
    if c.max_frames == 0 || c.max_width == 0 || c.max_height == 0 {
        return Err(invalid(format!(
            "config: max_frames ({}), max_width ({}) and max_height ({}) must be >= 1",
            c.max_frames, c.max_width, c.max_height
        )));
    }
    if c.flags & !(SNF_SCENE_RING | SNF_SCENE_DETERMINISTIC) != 0 {
        return Err(invalid(format!("config->flags {:#x} has unknown bits", c.flags)));
    }
    if c.reserved != 0 {
        return Err(invalid("config->reserved must be 0"));
    }
    let pixels = u64::from(c.max_frames).saturating_mul(u64::from(c.max_width) * u64::from(c.max_height));
    let downscale = match c.downscale {
        // Never below one fitted pixel a side (a capacity of very many frames).
        0 => fitted_downscale(pixels, MAX_FITTED_PIXELS).min(c.max_width.min(c.max_height)),
        k if k <= c.max_width.min(c.max_height) => k,
        k => {
            return Err(invalid(format!(
                "config->downscale {k} exceeds the frame size {}x{}",
                c.max_width, c.max_height
            )))
        }
    };
    let mut f = FitConfig { deterministic: c.flags & SNF_SCENE_DETERMINISTIC != 0, ..FitConfig::default() };
    let medium = match c.medium {
        SNF_MEDIUM_AUTO => Medium::Auto,
        SNF_MEDIUM_NONE => Medium::Fixed(MediumKind::None),
        SNF_MEDIUM_HOMOGENEOUS => Medium::Fixed(MediumKind::Homogeneous),
        SNF_MEDIUM_FIELD => Medium::Fixed(MediumKind::Field),
        m => return Err(invalid(format!("config->medium {m} is not an SNF_MEDIUM_* value"))),
    };
    f.color_space = match c.composite {
        0 => ColorSpace::Linear,
        1 => ColorSpace::Display,
        m => return Err(invalid(format!("config->composite {m} is not an SNF_COMPOSITE_* value"))),
    };
    if c.memory_budget != 0 {
        f.memory_budget = c.memory_budget;
    }
    if c.rays_per_step != 0 {
        f.rays_per_step = c.rays_per_step;
    }
    if c.samples_per_ray != 0 {
        f.samples_per_ray = c.samples_per_ray;
    }
    if c.lr_decay_steps != 0 {
        f.adam.decay_steps = c.lr_decay_steps;
    }
    if c.seed != 0 {
        f.seed = c.seed;
    }
    let g = &mut f.field.grid;
    for (dst, v) in [(&mut g.levels, c.grid_levels), (&mut g.log2_table, c.grid_log2_table)] {
        if v != 0 {
            *dst = v;
        }
    }
    if c.grid_max_resolution != 0 {
        g.max_resolution = c.grid_max_resolution;
        g.base_resolution = g.base_resolution.min(c.grid_max_resolution);
    }
    if c.mlp_width != 0 {
        f.field.width = c.mlp_width;
    }
    f.field.layout().map_err(|e| invalid(format!("config: {e}")))?;
    f.validate().map_err(|e| invalid(format!("config: {e}")))?;
    // Capacity left at its defaults shrinks to the budget; capacity the caller chose is
    // honoured or refused.
    let defaults = c.grid_levels == 0 && c.grid_log2_table == 0 && c.rays_per_step == 0;
    let policy = if defaults { BudgetPolicy::Shrink } else { BudgetPolicy::Exact };
    let capacity = Capacity::frames_of(c.max_frames, c.max_width / downscale, c.max_height / downscale);
    Ok(Asked { config: f, capacity, medium, policy, downscale })
}

fn fill_footprint(out: &mut snf_footprint, plan: &MemoryPlan, budget: u64) -> Outcome<()> {
    let items = plan.items();
    if items.len() > SNF_FOOTPRINT_MAX_ITEMS {
        return Err(Failure {
            status: SNF_ERROR_INTERNAL,
            message: format!("{} buffers exceed SNF_FOOTPRINT_MAX_ITEMS", items.len()),
        });
    }
    out.item_count = items.len() as u32;
    out.total_bytes = plan.total_bytes();
    out.budget_bytes = budget;
    for (dst, b) in out.items.iter_mut().zip(items) {
        write_c_string(&mut dst.name, &b.name);
        dst.bytes = b.allocated();
    }
    Ok(())
}

/// Plans and checks a scene config; fills `footprint` when given, also when over budget (with
/// the capacity as asked when not even the smallest one fits).
fn plan_checked(e: &SnfEngine, c: &snf_scene_config, footprint: Option<&mut snf_footprint>) -> Outcome<()> {
    let Asked { config, capacity: cap, medium, policy, .. } = fit_config(c)?;
    let (plan, shrunk) = match Session::plan(cap, &config, medium, policy) {
        Ok(p) => (p.memory, Ok(())),
        Err(err) => (Session::plan(cap, &config, medium, BudgetPolicy::Exact)?.memory, Err(err)),
    };
    if let Some(fp) = footprint {
        fill_footprint(fp, &plan, config.memory_budget)?;
    }
    shrunk?;
    plan.check(config.memory_budget, e.ctx.caps().max_storage_range)?;
    Ok(())
}

/// See the header.
///
/// # Safety
/// Pointers null or valid as the header says.
#[no_mangle]
pub unsafe extern "C" fn snf_scene_plan(
    engine: *const SnfEngine,
    config: *const snf_scene_config,
    footprint: *mut snf_footprint,
) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (e, c, fp) =
            unsafe { (engine_ref(engine)?, sized_ref(config, "config")?, sized_mut(footprint, "footprint")?) };
        plan_checked(e, c, Some(fp))?;
        Ok(SNF_OK)
    })
}

/// See the header.
///
/// # Safety
/// Pointers null or valid as the header says.
#[no_mangle]
pub unsafe extern "C" fn snf_scene_create(
    engine: *mut SnfEngine,
    config: *const snf_scene_config,
    footprint: *mut snf_footprint,
    scene: *mut *mut SnfScene,
) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (e, c, out) = unsafe { (engine_ref(engine)?, sized_ref(config, "config")?, out_ptr(scene, "scene")?) };
        *out = std::ptr::null_mut();
        // SAFETY: forwarded contract.
        let fp = if footprint.is_null() { None } else { Some(unsafe { sized_mut(footprint, "footprint")? }) };
        plan_checked(e, c, fp)?;
        let a = fit_config(c)?;
        let mut session = Session::create(&e.ctx, a.capacity, &a.config, a.medium, a.policy)?;
        session.set_ring(c.flags & SNF_SCENE_RING != 0);
        session.set_input_downscale(a.downscale)?;
        let s = SnfScene { session, frames_added: 0, _ctx: e.ctx.clone() };
        *out = Box::into_raw(Box::new(s));
        Ok(SNF_OK)
    })
}

/// See the header.
///
/// # Safety
/// `scene` is null or a live handle, not used after this call.
#[no_mangle]
pub unsafe extern "C" fn snf_scene_destroy(scene: *mut SnfScene) {
    if !scene.is_null() {
        // SAFETY: a live handle from Box::into_raw, given up by the caller.
        let _ = std::panic::catch_unwind(|| drop(unsafe { Box::from_raw(scene) }));
    }
}

/// See the header.
///
/// # Safety
/// Pointers null or valid as the header says.
#[no_mangle]
pub unsafe extern "C" fn snf_scene_frame_count(scene: *const SnfScene, count: *mut u32) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (s, count) = unsafe { (scene_mut(scene.cast_mut())?, out_ptr(count, "count")?) };
        *count = s.session.frame_count() as u32;
        Ok(SNF_OK)
    })
}

/// See the header.
///
/// # Safety
/// The arrays are null or hold 16 doubles.
#[no_mangle]
pub unsafe extern "C" fn snf_pose_from_opencv(opencv_c2w: *const f64, opengl_c2w: *mut f64) -> SnfStatus {
    guard(|| {
        if opencv_c2w.is_null() || opengl_c2w.is_null() {
            return Err(invalid("pose pointer is NULL"));
        }
        let mut m = [0.0f64; 16];
        // SAFETY: 16 readable doubles per the contract (copied first: in place is allowed).
        unsafe { std::ptr::copy_nonoverlapping(opencv_c2w, m.as_mut_ptr(), 16) };
        for r in 0..4 {
            // Camera y and z axes (columns 1 and 2 of the rotation) flip.
            m[r * 4 + 1] = -m[r * 4 + 1];
            m[r * 4 + 2] = -m[r * 4 + 2];
        }
        // SAFETY: 16 writable doubles per the contract.
        unsafe { std::ptr::copy_nonoverlapping(m.as_ptr(), opengl_c2w, 16) };
        Ok(SNF_OK)
    })
}

/// A checked camera: intrinsics and pose.
fn camera(c: &snf_camera, what: &str) -> Outcome<(Intrinsics, Pose)> {
    // SAFETY: a reference to a whole snf_camera.
    let c = unsafe { sized_ref(c, what) }?;
    if c.width == 0 || c.height == 0 {
        return Err(invalid(format!("{what}: width and height must be >= 1")));
    }
    let v = [c.fx, c.fy, c.cx, c.cy, c.k1, c.k2, c.p1, c.p2];
    if v.iter().any(|x| !x.is_finite()) || c.fx <= 0.0 || c.fy <= 0.0 {
        return Err(invalid(format!("{what}: fx, fy must be finite and > 0, the rest finite")));
    }
    let mut pose = [[0.0; 4]; 4];
    for (i, row) in pose.iter_mut().enumerate() {
        row.copy_from_slice(&c.pose[i * 4..i * 4 + 4]);
    }
    check_pose(&pose).map_err(|m| invalid(format!("{what}.pose: {m}")))?;
    let d = Distortion { k1: c.k1, k2: c.k2, p1: c.p1, p2: c.p2 };
    let intr = Intrinsics {
        width: c.width,
        height: c.height,
        fx: c.fx,
        fy: c.fy,
        cx: c.cx,
        cy: c.cy,
        distortion: if d.is_identity() { None } else { Some(d) },
    };
    Ok((intr, pose))
}

/// See the header.
///
/// # Safety
/// Pointers null or valid as the header says; image data spans height rows of row_stride bytes.
#[no_mangle]
pub unsafe extern "C" fn snf_scene_add_frame(scene: *mut SnfScene, frame: *const snf_frame) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (s, f) = unsafe { (scene_mut(scene)?, sized_ref(frame, "frame")?) };
        if s.session.is_loaded() {
            return Err(Failure {
                status: SNF_ERROR_STATE,
                message: "a loaded scene holds no frames and takes none".into(),
            });
        }
        if f.flags & !SNF_FRAME_HOLDOUT != 0 {
            return Err(invalid(format!("frame->flags {:#x} has unknown bits", f.flags)));
        }
        let (intr, pose) = camera(&f.camera, "frame->camera")?;
        let (max_w, max_h) = input_size(s);
        if intr.width > max_w || intr.height > max_h {
            return Err(invalid(format!(
                "frame->camera is {}x{}, larger than the scene's maximum {max_w}x{max_h}",
                intr.width, intr.height
            )));
        }
        let size = (intr.width, intr.height);
        let image = pixels::read_color(&f.image, "frame->image", size)?;
        let depth =
            if f.depth.data.is_null() { None } else { Some(pixels::read_depth(&f.depth, "frame->depth", size)?) };
        s.frames_added += 1;
        s.session.add_frame(Frame {
            stem: format!("frame_{:04}", s.frames_added - 1),
            image,
            intrinsics: intr,
            pose,
            depth,
            clear: None,
            split: if f.flags & SNF_FRAME_HOLDOUT != 0 { Split::Test } else { Split::Train },
        })?;
        Ok(SNF_OK)
    })
}

/// The largest frame a scene takes, as the caller gives it (its capacity times the downscale).
fn input_size(s: &mut SnfScene) -> (u32, u32) {
    let k = s.session.input_downscale();
    let (w, h) = s.session.gpu().capacity().max_size;
    (w.saturating_mul(k), h.saturating_mul(k))
}

/// See the header.
///
/// # Safety
/// Pointers null or valid as the header says; the callback follows its contract.
#[no_mangle]
pub unsafe extern "C" fn snf_scene_fit(
    scene: *mut SnfScene,
    options: *const snf_fit_options,
    result: *mut snf_fit_result,
) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (s, o) = unsafe { (scene_mut(scene)?, sized_ref(options, "options")?) };
        // SAFETY: forwarded contract.
        let result = if result.is_null() { None } else { Some(unsafe { sized_mut(result, "result")? }) };
        if o.steps == 0 && o.time_limit_s <= 0.0 {
            return Err(invalid("options: set steps or time_limit_s (or both)"));
        }
        if !o.time_limit_s.is_finite() || o.time_limit_s < 0.0 {
            return Err(invalid(format!("options->time_limit_s {} must be finite and >= 0", o.time_limit_s)));
        }
        let (cb, user) = (o.progress, o.user_data);
        let mut progress = |p: &scatternerf::fit::Progress| {
            let Some(f) = cb else { return Control::Continue };
            let c = snf_progress {
                step: p.step,
                steps: p.steps,
                loss: p.loss,
                psnr: p.psnr,
                seconds: p.seconds,
                skipped: p.skipped,
                reserved: 0,
            };
            // SAFETY: the caller's callback, with a pointer valid for the call.
            if unsafe { f(&c, user) } != 0 {
                Control::Cancel
            } else {
                Control::Continue
            }
        };
        let steps = (o.steps != 0).then_some(o.steps);
        let end = s.session.fit(steps, o.time_limit_s, &mut progress)?;
        if let Some(r) = result {
            r.steps = end.last.step;
            r.skipped = end.last.skipped;
            r.cancelled = u32::from(end.cancelled);
            r.seconds = end.seconds;
            r.loss = end.last.loss;
            r.psnr = end.last.psnr;
        }
        Ok(if end.cancelled { SNF_CANCELLED } else { SNF_OK })
    })
}

/// See the header.
///
/// # Safety
/// Pointers null or valid as the header says; output images span their rows.
#[no_mangle]
pub unsafe extern "C" fn snf_scene_render(
    scene: *mut SnfScene,
    request: *const snf_render_request,
    output: *mut snf_render_output,
) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (s, r, o) = unsafe { (scene_mut(scene)?, sized_ref(request, "request")?, sized_mut(output, "output")?) };
        if !s.session.is_fitted() {
            return Err(not_fitted());
        }
        if r.flags & !SNF_RENDER_CLEAR_SCENE_ONLY != 0 {
            return Err(invalid(format!("request->flags {:#x} has unknown bits", r.flags)));
        }
        if !(r.fog_scale.is_finite() && r.fog_scale >= 0.0) {
            return Err(invalid(format!("request->fog_scale {} must be finite and >= 0", r.fog_scale)));
        }
        let camera = if r.frame >= 0 {
            let n = s.session.frame_count();
            s.session
                .input_camera(r.frame as usize)
                .ok_or_else(|| invalid(format!("request->frame {} out of range ({n} frames)", r.frame)))?
        } else if r.frame == -1 {
            if r.camera.is_null() {
                return Err(invalid("request->camera is NULL with frame -1"));
            }
            // SAFETY: a valid snf_camera per the contract (its struct_size is checked).
            camera(unsafe { &*r.camera }, "request->camera")?
        } else {
            return Err(invalid(format!("request->frame {} must be a frame index or -1", r.frame)));
        };
        let size = (camera.0.width, camera.0.height);
        let mut dehazed = Writer::new(&o.dehazed, "output->dehazed", &COLOR_FORMATS, size)?;
        let mut foggy = Writer::new(&o.foggy, "output->foggy", &COLOR_FORMATS, size)?;
        let mut depth = Writer::new(&o.depth, "output->depth", &[SNF_FORMAT_F32, SNF_FORMAT_U16_MM], size)?;
        let mut trans = Writer::new(&o.transmission, "output->transmission", &[SNF_FORMAT_F32], size)?;
        let enc = codec(s.session.config().color_space).1;
        let encode = |c: [f32; 3]| c.map(|v| enc(f64::from(v)) as f32);
        // Frames are dehazed through their own pixels and the other frames' (Session::dehaze),
        // after the render (at fog scale 1 it leaves the frame's render for the fusion).
        let through_observation = r.frame >= 0 && !s.session.is_loaded() && r.flags & SNF_RENDER_CLEAR_SCENE_ONLY == 0;
        let target = if r.frame >= 0 { Target::Frame(r.frame as usize) } else { Target::Camera(&camera.0, &camera.1) };
        if s.session.input_downscale() > 1 {
            // Fitted shrunk: rendered at the fitted size and brought back to the caller's.
            let dehaze = through_observation && dehazed.is_some();
            let (up, _) = s.session.render_at_input(target, r.fog_scale, dehaze)?;
            let colour = if dehaze { &up.dehazed } else { &up.render.clear };
            for p in 0..(size.0 as usize * size.1 as usize) {
                let rgb = |img: &scatternerf::data::image::RgbImage| [0, 1, 2].map(|c| img.data[p * 3 + c]);
                if let Some(wr) = dehazed.as_mut() {
                    wr.color(p, rgb(colour));
                }
                if let Some(wr) = foggy.as_mut() {
                    wr.color(p, rgb(&up.render.foggy));
                }
                if let Some(wr) = depth.as_mut() {
                    wr.scalar(p, up.render.depth[p]);
                }
                if let Some(wr) = trans.as_mut() {
                    wr.scalar(p, up.render.transmission[p]);
                }
            }
            return Ok(SNF_OK);
        }
        let mut clear = dehazed.as_mut().filter(|_| !through_observation);
        s.session.render(target, r.fog_scale, &mut |px| {
            let p = px.index;
            if let Some(wr) = foggy.as_mut() {
                wr.color(p, encode(px.out.foggy));
            }
            if let Some(wr) = clear.as_mut() {
                wr.color(p, encode(px.out.clear));
            }
            if let Some(wr) = depth.as_mut() {
                wr.scalar(p, px.z_depth);
            }
            if let Some(wr) = trans.as_mut() {
                wr.scalar(p, px.out.transmission);
            }
        })?;
        if let Some(wr) = dehazed.as_mut().filter(|_| through_observation) {
            s.session.dehaze(r.frame as usize, &mut |p, c| wr.color(p, c))?;
        }
        Ok(SNF_OK)
    })
}

fn not_fitted() -> Failure {
    Failure { status: SNF_ERROR_STATE, message: "the scene is not fitted yet: call snf_scene_fit first".into() }
}

/// See the header.
///
/// # Safety
/// Pointers null or valid as the header says.
#[no_mangle]
pub unsafe extern "C" fn snf_scene_fog_estimate(scene: *mut SnfScene, fog: *mut snf_fog_estimate) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (s, out) = unsafe { (scene_mut(scene)?, sized_mut(fog, "fog")?) };
        if !s.session.is_fitted() {
            return Err(not_fitted());
        }
        let e = s.session.fog()?;
        out.medium = medium_code(e.medium);
        out.sigma_p = e.sigma_p;
        out.airlight = e.airlight;
        out.visibility = e.visibility;
        out.sigma_measured = s.session.fog_measured().unwrap_or(f64::NAN);
        write_c_string(&mut out.reason, s.session.medium_reason());
        let measured = s.session.gpu().calibration().and_then(|c| c.fog);
        out.dehaze_sigma_p = measured.map_or(f64::NAN, |f| f.sigma_p);
        out.dehaze_sigma_rel_std = measured.map_or(f64::NAN, |f| f.rel_std);
        let profile = measured.and_then(|f| f.profile);
        out.dehaze_scale_height = match (measured, profile) {
            (None, _) => f64::NAN,
            (Some(_), None) => f64::INFINITY,
            (Some(_), Some(p)) => p.scale,
        };
        out.dehaze_up = profile.map_or([0.0; 3], |p| p.up);
        out.dehaze_base = profile.map_or(0.0, |p| p.base);
        // As report::fog_measured encodes it (that module needs the `io` feature the library
        // is built without).
        let encode = scatternerf::render::codec(s.session.gpu().config.color_space).1;
        out.dehaze_airlight = measured.map_or([f64::NAN; 3], |f| f.airlight.map(encode));
        Ok(SNF_OK)
    })
}

fn saved(s: &mut SnfScene) -> Outcome<SavedScene> {
    if !s.session.is_fitted() {
        return Err(not_fitted());
    }
    Ok(s.session.save()?)
}

/// See the header.
///
/// # Safety
/// Pointers null or valid as the header says (path NUL-terminated).
#[no_mangle]
pub unsafe extern "C" fn snf_scene_save(scene: *mut SnfScene, path: *const c_char) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (s, path) = unsafe { (scene_mut(scene)?, c_path(path)?) };
        saved(s)?.save(std::path::Path::new(&path)).map_err(io_failure)?;
        Ok(SNF_OK)
    })
}

/// See the header.
///
/// # Safety
/// Pointers null or valid as the header says; `buffer` holds `capacity` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn snf_scene_save_to_memory(
    scene: *mut SnfScene,
    buffer: *mut c_void,
    capacity: usize,
    size: *mut usize,
) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (s, size) = unsafe { (scene_mut(scene)?, out_ptr(size, "size")?) };
        let bytes = saved(s)?.to_bytes()?;
        *size = bytes.len();
        if buffer.is_null() {
            return Ok(SNF_OK);
        }
        if capacity < bytes.len() {
            return Err(Failure {
                status: SNF_ERROR_BUFFER_TOO_SMALL,
                message: format!("the saved scene needs {} bytes; the buffer holds {capacity}", bytes.len()),
            });
        }
        // SAFETY: `capacity` writable bytes per the contract, and bytes.len() <= capacity.
        unsafe { std::ptr::copy_nonoverlapping(bytes.as_ptr(), buffer.cast::<u8>(), bytes.len()) };
        Ok(SNF_OK)
    })
}

fn io_failure(e: scatternerf::Error) -> Failure {
    Failure { status: SNF_ERROR_IO, message: e.to_string() }
}

/// # Safety
/// `path` is null or NUL-terminated.
unsafe fn c_path(path: *const c_char) -> Outcome<String> {
    if path.is_null() {
        return Err(invalid("path is NULL"));
    }
    // SAFETY: NUL-terminated per the contract.
    Ok(unsafe { CStr::from_ptr(path) }.to_string_lossy().into_owned())
}

fn from_saved(e: &SnfEngine, saved: SavedScene) -> Outcome<SnfScene> {
    Ok(SnfScene { session: Session::load(&e.ctx, &saved, &[])?, frames_added: 0, _ctx: e.ctx.clone() })
}

/// See the header.
///
/// # Safety
/// Pointers null or valid as the header says.
#[no_mangle]
pub unsafe extern "C" fn snf_scene_load(
    engine: *mut SnfEngine,
    path: *const c_char,
    scene: *mut *mut SnfScene,
) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (e, path, out) = unsafe { (engine_ref(engine)?, c_path(path)?, out_ptr(scene, "scene")?) };
        *out = std::ptr::null_mut();
        let p = std::path::Path::new(&path);
        if !p.is_file() {
            return Err(Failure { status: SNF_ERROR_IO, message: format!("{path}: no such file") });
        }
        let s = from_saved(e, SavedScene::load(p)?)?;
        *out = Box::into_raw(Box::new(s));
        Ok(SNF_OK)
    })
}

/// See the header.
///
/// # Safety
/// Pointers null or valid as the header says; `data` holds `size` readable bytes.
#[no_mangle]
pub unsafe extern "C" fn snf_scene_load_from_memory(
    engine: *mut SnfEngine,
    data: *const c_void,
    size: usize,
    scene: *mut *mut SnfScene,
) -> SnfStatus {
    guard(|| {
        // SAFETY: forwarded contract.
        let (e, out) = unsafe { (engine_ref(engine)?, out_ptr(scene, "scene")?) };
        *out = std::ptr::null_mut();
        if data.is_null() {
            return Err(invalid("data is NULL"));
        }
        // SAFETY: `size` readable bytes per the contract.
        let bytes = unsafe { std::slice::from_raw_parts(data.cast::<u8>(), size) };
        let s = from_saved(e, SavedScene::from_bytes(bytes, "<memory>")?)?;
        *out = Box::into_raw(Box::new(s));
        Ok(SNF_OK)
    })
}
