//! The `scatternerf` command line: `demo`, `fit`, `generate`. Run `scatternerf help`.

use scatternerf::data::color::ColorSpace;
use scatternerf::data::image_io::{save_gray16, save_rgb8};
use scatternerf::data::synthetic::{self, FogModel, SyntheticConfig};
use scatternerf::data::transforms;
use scatternerf::fit::{choose_medium, fit, Control, FitConfig, GpuScene, Progress, SavedCamera, SavedScene};
use scatternerf::gpu::{Context, ContextOptions, DeviceSelector};
use scatternerf::model::MediumKind;
use scatternerf::report::{write_outputs, Report};
use std::io::Write;
use std::path::{Path, PathBuf};

const USAGE: &str = "scatternerf: fit a foggy multi-view clip, render it dehazed, report the fog

usage:
  scatternerf demo [--out DIR] [--medium auto|none|homogeneous|field] [--steps N] [--time S] [--seed S] [--device D]
      generate the built-in foggy street (DIR/scene), fit it, write outputs and the report
      to DIR (default out/demo) and print the table of what it reached
  scatternerf fit SCENE_DIR --out DIR [--medium auto|none|homogeneous|field] [--steps N] [--time S]
                  [--memory-budget MiB] [--color-space linear|display] [--seed S] [--device D]
      fit a scene in the instant-ngp / nerfstudio transforms.json layout; --config FILE.json
      sets any FitConfig field (capacity, rays, samples, losses, optimiser; see report.json)
      writes DIR/scene.snf too (the fitted scene, for render)
  scatternerf render FITTED.snf --out DIR [--frame N] [--pose M00,...,M33]
                  [--intrinsics FX,FY,CX,CY,W,H] [--fog-scale K] [--device D]
      render fitted frames (all by default) or a new camera-to-world pose (row-major, OpenGL
      convention) at fog scale K (0: dehazed, 1: as fitted, 2: twice as dense)
  scatternerf generate DIR [--fog none|homogeneous|height] [--sigma X] [--height-scale M]
                  [--frames N] [--width W] [--height H] [--seed S] [--color-space linear|display]
      write the built-in synthetic scene (frames, clear frames, depth, transforms.json)

--device takes an index or part of a device name (also SNF_DEVICE).";

/// Pixels fitted at most (all frames together); larger captures are downscaled.
const MAX_PIXELS: u64 = 8 << 20;

struct Args {
    positional: Vec<String>,
    flags: Vec<(String, String)>,
}

fn parse(argv: &[String]) -> Result<Args, String> {
    let mut a = Args { positional: Vec::new(), flags: Vec::new() };
    let mut it = argv.iter();
    while let Some(x) = it.next() {
        if let Some(name) = x.strip_prefix("--") {
            let v = it.next().ok_or_else(|| format!("--{name} needs a value"))?;
            a.flags.push((name.to_string(), v.clone()));
        } else {
            a.positional.push(x.clone());
        }
    }
    Ok(a)
}

impl Args {
    fn take(&mut self, name: &str) -> Option<String> {
        let i = self.flags.iter().position(|(k, _)| k == name)?;
        Some(self.flags.remove(i).1)
    }
    fn num<T: std::str::FromStr>(&mut self, name: &str) -> Result<Option<T>, String> {
        match self.take(name) {
            None => Ok(None),
            Some(v) => v.parse().map(Some).map_err(|_| format!("--{name}: {v:?} is not a valid number")),
        }
    }
    fn finish(&self) -> Result<(), String> {
        match self.flags.first() {
            Some((k, _)) => Err(format!("unknown option --{k} (see scatternerf help)")),
            None => Ok(()),
        }
    }
}

fn color_space(v: Option<String>) -> Result<ColorSpace, String> {
    match v.as_deref() {
        None | Some("linear") => Ok(ColorSpace::Linear),
        Some("display") => Ok(ColorSpace::Display),
        Some(o) => Err(format!("--color-space {o:?}: expected linear or display")),
    }
}

fn context(device: Option<String>) -> Result<std::sync::Arc<Context>, String> {
    let device = device.map(|d| DeviceSelector::parse(&d)).unwrap_or_default();
    Context::new(&ContextOptions { device, ..Default::default() }).map_err(|e| e.to_string())
}

fn progress_bar(p: &Progress) -> Control {
    let width = 30;
    let done = ((p.step as usize * width) / p.steps.max(1) as usize).min(width);
    eprint!(
        "\r[{}{}] step {:>5}/{} loss {:.5} psnr {:>5.2} dB {:>6.1} s{}",
        "#".repeat(done),
        ".".repeat(width - done),
        p.step,
        p.steps,
        p.loss,
        p.psnr,
        p.seconds,
        if p.skipped > 0 { format!(" ({} skipped)", p.skipped) } else { String::new() }
    );
    let _ = std::io::stderr().flush();
    Control::Continue
}

fn run_fit(
    scene_dir: &Path,
    out: &Path,
    config: &FitConfig,
    device: Option<String>,
    auto: bool,
) -> Result<Report, String> {
    let scene = transforms::load(scene_dir).map_err(|e| e.to_string())?;
    // Frames live on the GPU at the resolution fitted: shrink large captures by the smallest
    // integer factor that brings them to MAX_PIXELS (and within a storage-buffer binding).
    let mut factor = 1;
    while scene.pixel_count() / u64::from(factor * factor) > MAX_PIXELS {
        factor += 1;
    }
    let scene = if factor > 1 {
        eprintln!(
            "{} pixels in all: fitting at 1/{factor} resolution ({} pixels)",
            scene.pixel_count(),
            scene.pixel_count() / u64::from(factor * factor)
        );
        scene.downscaled(factor)
    } else {
        scene
    };
    let mut config = *config;
    let reason = if auto {
        let (m, why) = choose_medium(&scene, config.color_space);
        config.field.medium = m;
        eprintln!("{why}");
        why
    } else {
        format!("requested: {:?}", config.field.medium)
    };
    let (config, shrunk) = GpuScene::fit_to_budget(scatternerf::fit::gpu_scene::Capacity::of(&scene), &config)
        .map_err(|e| e.to_string())?;
    if let Some(last) = shrunk.last() {
        eprintln!("capacity reduced to fit the memory budget of {} MiB: {last}", config.memory_budget >> 20);
    }
    let config = &config;
    let ctx = context(device)?;
    let (plan, _) = GpuScene::plan(&scene, config).map_err(|e| e.to_string())?;
    eprintln!(
        "scene {}: {} frames ({} test), device memory plan:\n{plan}",
        scene_dir.display(),
        scene.frames.len(),
        scene.split(scatternerf::data::Split::Test).count()
    );
    let fitted = fit(&ctx, &scene, config, &mut progress_bar).map_err(|e| e.to_string())?;
    eprintln!();
    let mut gpu = fitted.gpu;
    eprintln!("rendering {} frames and writing {}", scene.frames.len(), out.display());
    let report = write_outputs(&mut gpu, &scene, &fitted.outcome, &reason, out).map_err(|e| e.to_string())?;
    let saved = out.join("scene.snf");
    SavedScene::from_fit(&mut gpu, &scene).and_then(|s| s.save(&saved)).map_err(|e| e.to_string())?;
    eprintln!("saved the fitted scene to {} (scatternerf render {} --out DIR ...)", saved.display(), saved.display());
    Ok(report)
}

fn parse_floats(text: &str, n: usize, what: &str) -> Result<Vec<f64>, String> {
    let v: Vec<f64> = text
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>().map_err(|_| format!("{what}: {s:?} is not a number")))
        .collect::<Result<_, _>>()?;
    if v.len() != n {
        return Err(format!("{what}: expected {n} numbers, got {}", v.len()));
    }
    Ok(v)
}

fn render_cmd(a: &mut Args) -> Result<(), String> {
    let file = a.positional.first().cloned().ok_or("render needs a FITTED.snf file")?;
    let out = PathBuf::from(a.take("out").ok_or("render needs --out DIR")?);
    let k: f32 = a.num("fog-scale")?.unwrap_or(1.0);
    if !(k.is_finite() && k >= 0.0) {
        return Err("--fog-scale must be >= 0".into());
    }
    let device = a.take("device");
    let frame: Option<usize> = a.num("frame")?;
    let pose = a.take("pose");
    let intr = a.take("intrinsics");
    a.finish()?;
    let saved = SavedScene::load(Path::new(&file)).map_err(|e| e.to_string())?;
    let mut extra = Vec::new();
    if let Some(p) = pose {
        let m = parse_floats(&p, 16, "--pose (camera-to-world, row-major, OpenGL convention)")?;
        let pose = [
            [m[0], m[1], m[2], m[3]],
            [m[4], m[5], m[6], m[7]],
            [m[8], m[9], m[10], m[11]],
            [m[12], m[13], m[14], m[15]],
        ];
        scatternerf::data::camera::check_pose(&pose).map_err(|e| format!("--pose: {e}"))?;
        let intrinsics = match intr {
            Some(t) => {
                let v = parse_floats(&t, 6, "--intrinsics (fx,fy,cx,cy,width,height)")?;
                if v[0] <= 0.0 || v[1] <= 0.0 || v[4] < 1.0 || v[5] < 1.0 {
                    return Err("--intrinsics: focal lengths and sizes must be positive".into());
                }
                scatternerf::data::camera::Intrinsics {
                    width: v[4] as u32,
                    height: v[5] as u32,
                    fx: v[0],
                    fy: v[1],
                    cx: v[2],
                    cy: v[3],
                    distortion: None,
                }
            }
            None => saved.header.cameras.first().ok_or("the saved scene has no camera")?.intrinsics,
        };
        extra.push(SavedCamera { stem: "pose".into(), intrinsics, pose });
    } else if intr.is_some() {
        return Err("--intrinsics needs --pose".into());
    }
    let ctx = context(device)?;
    let (mut gpu, cams) = saved.to_gpu(&ctx, &extra).map_err(|e| e.to_string())?;
    let indices: Vec<usize> = match (frame, extra.is_empty()) {
        (Some(i), _) if i >= saved.header.cameras.len() => {
            return Err(format!("--frame {i}: the scene has {} frames", saved.header.cameras.len()))
        }
        (Some(i), true) => vec![i],
        (Some(i), false) => vec![i, cams.frames.len() - 1],
        (None, false) => vec![cams.frames.len() - 1],
        (None, true) => (0..saved.header.cameras.len()).collect(),
    };
    std::fs::create_dir_all(&out).map_err(|e| format!("{}: {e}", out.display()))?;
    for i in indices {
        let f = &cams.frames[i];
        let r = scatternerf::render::render_frame(&mut gpu, f, i, k).map_err(|e| e.to_string())?;
        let stem = &f.stem;
        let err = |e: scatternerf::Error| e.to_string();
        save_rgb8(&out.join(format!("{stem}_foggy_k{k}.png")), &r.foggy).map_err(err)?;
        save_rgb8(&out.join(format!("{stem}_dehazed.png")), &r.dehazed).map_err(err)?;
        let scale = saved.header.depth_unit_scale;
        let raw: Vec<u16> = r
            .depth
            .iter()
            .map(|&z| if z > 0.0 { (f64::from(z) / scale).round().min(65535.0) as u16 } else { 0 })
            .collect();
        save_gray16(&out.join(format!("{stem}_depth.png")), f.image.width, f.image.height, &raw).map_err(err)?;
        let tr = scatternerf::render::gray(&r.transmission, f.image.width, f.image.height);
        save_rgb8(&out.join(format!("{stem}_transmission.png")), &tr).map_err(err)?;
        println!("rendered {stem} (fog scale {k}) to {}", out.display());
    }
    Ok(())
}

fn print_table(r: &Report) {
    let e = &r.evaluation;
    let q = |q: &Option<scatternerf::report::Quality>| match q {
        Some(q) => format!("{:.2} dB / {:.3}", q.psnr, q.ssim),
        None => "n/a".into(),
    };
    println!("\n| {} frames ({}) | PSNR / SSIM |", e.frames.len(), if e.held_out { "held out" } else { "all" });
    println!("|---|---|");
    println!("| foggy re-render vs input | {} |", q(&e.foggy));
    println!("| dehazed (frame through the fitted fog) vs clear | {} |", q(&e.dehazed));
    println!("| fitted clear scene rendered alone vs clear | {} |", q(&e.clear_render));
    println!("| dark channel prior vs clear | {} |", q(&e.dcp_baseline));
    println!("| foggy input vs clear | {} |", q(&e.foggy_input));
    let f = &r.fog;
    println!(
        "\nfog: sigma_p {:.4} /unit (visibility {:.1}), airlight [{:.3}, {:.3}, {:.3}], medium {:?}",
        f.sigma_p, f.visibility, f.airlight[0], f.airlight[1], f.airlight[2], f.medium
    );
    if let (Some(s), Some(a)) = (e.sigma_p_error, e.airlight_error) {
        println!("fog error vs ground truth: sigma_p {:.1}%, airlight {:.3}", 100.0 * s, a);
    }
    if let Some(d) = e.depth_mae {
        println!("depth MAE {d:.3} units");
    }
    println!(
        "fit: {} steps in {:.1} s ({} skipped), {:.1} MiB device memory",
        r.fit.steps,
        r.fit.seconds,
        r.fit.skipped,
        r.memory_bytes as f64 / 1048576.0
    );
}

/// The config and whether the medium is to be chosen automatically.
fn fit_config(a: &mut Args, mut c: FitConfig) -> Result<(FitConfig, bool), String> {
    if let Some(path) = a.take("config") {
        let text = std::fs::read_to_string(&path).map_err(|e| format!("--config {path}: {e}"))?;
        c = serde_json::from_str(&text).map_err(|e| format!("--config {path}: {e}"))?;
    }
    if let Some(s) = a.num::<u32>("steps")? {
        c.steps = s;
        c.adam.decay_steps = s;
    }
    if let Some(t) = a.num::<f64>("time")? {
        c.time_limit_s = t;
    }
    if let Some(s) = a.num::<u64>("seed")? {
        c.seed = s;
    }
    if let Some(m) = a.num::<u64>("memory-budget")? {
        c.memory_budget = m << 20;
    }
    c.color_space = color_space(a.take("color-space"))?;
    let auto = match a.take("medium").as_deref() {
        None | Some("auto") => true,
        Some("homogeneous") => {
            c.field.medium = MediumKind::Homogeneous;
            false
        }
        Some("none") => {
            c.field.medium = MediumKind::None;
            false
        }
        Some("field") => {
            c.field.medium = MediumKind::Field;
            false
        }
        Some(o) => return Err(format!("--medium {o:?}: expected auto, none, homogeneous or field")),
    };
    Ok((c, auto))
}

fn main() {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let result = (|| -> Result<(), String> {
        let Some(cmd) = argv.first() else { return Err(USAGE.into()) };
        let mut a = parse(&argv[1..])?;
        match cmd.as_str() {
            "help" | "--help" | "-h" => {
                println!("{USAGE}");
                Ok(())
            }
            "demo" => {
                let out = PathBuf::from(a.take("out").unwrap_or_else(|| "out/demo".into()));
                let device = a.take("device");
                // Sized for the 3-minute budget on a 2-core machine with lavapipe: ~600 steps.
                let d = FitConfig::default();
                let adam = scatternerf::network::AdamConfig { decay_steps: 600, ..d.adam };
                let defaults = FitConfig { steps: 600, time_limit_s: 150.0, adam, ..d };
                let (config, auto) = fit_config(&mut a, defaults)?;
                a.finish()?;
                let scene_dir = out.join("scene");
                let t = std::time::Instant::now();
                let sc = SyntheticConfig { seed: config.seed, ..Default::default() };
                synthetic::write(&sc, &scene_dir).map_err(|e| e.to_string())?;
                eprintln!(
                    "generated the built-in foggy street in {} ({:.1} s)",
                    scene_dir.display(),
                    t.elapsed().as_secs_f64()
                );
                let r = run_fit(&scene_dir, &out, &config, device, auto)?;
                print_table(&r);
                println!("total {:.1} s; outputs in {}", t.elapsed().as_secs_f64(), out.display());
                Ok(())
            }
            "fit" => {
                let scene = a.positional.first().cloned().ok_or("fit needs a SCENE_DIR")?;
                let out = a.take("out").ok_or("fit needs --out DIR")?;
                let device = a.take("device");
                let (config, auto) = fit_config(&mut a, FitConfig::default())?;
                a.finish()?;
                let r = run_fit(Path::new(&scene), Path::new(&out), &config, device, auto)?;
                print_table(&r);
                Ok(())
            }
            "render" => render_cmd(&mut a),
            "generate" => {
                let dir = a.positional.first().cloned().ok_or("generate needs a DIR")?;
                let mut c = SyntheticConfig::default();
                let sigma = a.num::<f64>("sigma")?.unwrap_or(0.04);
                let hs = a.num::<f64>("height-scale")?.unwrap_or(4.0);
                c.fog = match a.take("fog").as_deref() {
                    None | Some("homogeneous") => FogModel::Homogeneous { sigma_p: sigma },
                    Some("none") => FogModel::None,
                    Some("height") => FogModel::Height { sigma_p: sigma, height_scale: hs },
                    Some(o) => return Err(format!("--fog {o:?}: expected none, homogeneous or height")),
                };
                c.frames = a.num("frames")?.unwrap_or(c.frames);
                c.width = a.num("width")?.unwrap_or(c.width);
                c.height = a.num("height")?.unwrap_or(c.height);
                c.seed = a.num("seed")?.unwrap_or(c.seed);
                c.color_space = color_space(a.take("color-space"))?;
                a.finish()?;
                let s = synthetic::write(&c, Path::new(&dir)).map_err(|e| e.to_string())?;
                println!("wrote {} frames to {dir}", s.frames.len());
                Ok(())
            }
            other => Err(format!("unknown command {other:?}\n\n{USAGE}")),
        }
    })();
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}
