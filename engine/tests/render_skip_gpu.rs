//! `render_skip` and `render_dispatch` against [`scatternerf::reference::skipping`]: on random
//! grids, segments and densities (rays that stop, empty cells, a NaN cell, a tail of rays
//! past a workgroup), every round evaluates exactly the samples the reference evaluates, gives
//! them distinct consecutive rows with their position and direction, counts them, and sizes
//! the indirect dispatches from the count.

use scatternerf::gpu::{BoundKernel, ContextOptions, Program};
use scatternerf::kernels::{self, render_dispatch as rd, render_skip as rs, PushConstants};
use scatternerf::reference::field::density;
use scatternerf::reference::skipping;
use scatternerf::testing::{self, Lcg, Scratch};

#[test]
fn render_skip_evaluates_what_the_reference_evaluates_and_sizes_the_dispatches() {
    let Some(ctx) = testing::context(ContextOptions::default()) else { return };
    let (rays, samples, res) = (70u32, 12u32, 4u32);
    let n = (rays * samples) as usize;
    let cells = res.pow(3) as usize;
    let mut rng = Lcg(23);
    let mut unit = || rng.next_signed().abs();
    let pos: Vec<f32> = (0..3 * n).map(|_| unit() as f32).collect();
    let dirs: Vec<f32> = (0..4 * rays as usize).map(|_| unit() as f32 - 0.5).collect();
    let mut grid: Vec<f32> = (0..cells).map(|c| if c % 3 == 0 { 0.0 } else { (3.0 * unit()) as f32 }).collect();
    grid[5] = f32::NAN;
    let mut si = vec![0.0f32; n * 10];
    for s in 0..n {
        si[s * 10 + 1] = (0.01 + 2.0 * unit()) as f32;
    }
    // Raw densities: a third of the rays dense enough to stop early.
    let raw: Vec<f32> =
        (0..n).map(|s| if (s / samples as usize) % 3 == 0 { 6.0 } else { (4.0 * unit()) as f32 - 5.0 }).collect();
    let mut sc = Scratch::new(
        &ctx,
        &[
            ("samples", n as u64 * 40),
            ("positions", n as u64 * 12),
            ("dirs", u64::from(rays) * 16),
            ("grid", cells as u64 * 4),
            ("slot_raw", n as u64 * 4),
            ("tau", u64::from(rays) * 4),
            ("slot_row", n as u64 * 4),
            ("row_pos", n as u64 * 12),
            ("row_dir", n as u64 * 16),
            ("counter", rs::COUNTER_BYTES),
        ],
    )
    .unwrap();
    sc.put_f32("samples", &si).unwrap();
    sc.put_f32("positions", &pos).unwrap();
    sc.put_f32("dirs", &dirs).unwrap();
    sc.put_f32("grid", &grid).unwrap();
    sc.put_u32("counter", &vec![0; rs::COUNTER_BYTES as usize / 4]).unwrap();
    let b = rs::Bindings {
        samples: sc.slice("samples"),
        positions: sc.slice("positions"),
        dirs: sc.slice("dirs"),
        grid: sc.slice("grid"),
        slot_raw: sc.slice("slot_raw"),
        tau: sc.slice("tau"),
        slot_row: sc.slice("slot_row"),
        row_pos: sc.slice("row_pos"),
        row_dir: sc.slice("row_dir"),
        counter: sc.slice("counter"),
    };
    let skip =
        BoundKernel::new(&ctx, ctx.pipeline(&rs::DECL, &rs::spec(samples, res)).unwrap(), &b.slices(), "skip").unwrap();
    let dispatch = BoundKernel::new(
        &ctx,
        ctx.pipeline(&rd::DECL, &[]).unwrap(),
        &rd::Bindings { counter: sc.slice("counter") }.slices(),
        "dispatch",
    )
    .unwrap();
    let per_group = [1u32, 64, 100, 7];
    let mut dpush = rd::Push { dispatches: per_group.len() as u32, per_group: [1; 15] };
    dpush.per_group[..4].copy_from_slice(&per_group);
    // The reference, ray by ray.
    let cell = |s: usize| {
        let c =
            [0, 1, 2].map(|a| ((f64::from(pos[3 * s + a]) * f64::from(res)).floor() as usize).min(res as usize - 1));
        f64::from(grid[(c[2] * res as usize + c[1]) * res as usize + c[0]])
    };
    let rounds = skipping::rounds(samples, 4);
    let mut want = vec![false; n];
    for r in 0..rays as usize {
        let range = r * samples as usize..(r + 1) * samples as usize;
        let g: Vec<f64> = range.clone().map(cell).collect();
        let d: Vec<f64> = range.clone().map(|s| f64::from(si[s * 10 + 1])).collect();
        let sigma: Vec<f64> = range.clone().map(|s| density(f64::from(raw[s])).0).collect();
        want[range].copy_from_slice(&skipping::evaluated(&g, &d, &sigma, &rounds));
    }
    assert!(want.iter().any(|w| *w) && want.iter().any(|w| !*w), "the inputs exercise both outcomes");
    let mut total = 0u32;
    let mut previous = 0;
    for &(first, count) in &rounds {
        // What render_scatter leaves of the previous round: the raw density where evaluated.
        let slot_raw: Vec<f32> = (0..n).map(|s| if want[s] { raw[s] } else { -1e30 }).collect();
        sc.put_f32("slot_raw", &slot_raw).unwrap();
        let words = sc.get_u32("counter", 2).unwrap();
        sc.put_u32("counter", &[0, words[1]]).unwrap();
        let push = rs::Push { rays, first, count, previous };
        let mut p = Program::record(&ctx, 2, false, |r| {
            r.dispatch(&skip, push.bytes(), [kernels::groups_for(rays, rs::WG), 1, 1])?;
            r.dispatch(&dispatch, dpush.bytes(), [1, 1, 1])
        })
        .unwrap();
        p.run().unwrap();
        let slot_row = sc.get_u32("slot_row", n).unwrap();
        let words = sc.get_u32("counter", 4 + 3 * per_group.len()).unwrap();
        let row_pos = sc.get_f32("row_pos", 3 * n).unwrap();
        let row_dir = sc.get_f32("row_dir", 4 * n).unwrap();
        let mut seen = vec![false; n];
        let mut kept = 0u32;
        for r in 0..rays as usize {
            for i in first..first + count {
                let s = r * samples as usize + i as usize;
                let row = slot_row[s];
                assert_eq!(row != rs::NONE, want[s], "ray {r} sample {i}: evaluated {}", row != rs::NONE);
                if row == rs::NONE {
                    continue;
                }
                let row = row as usize;
                assert!(!seen[row], "row {row} given twice");
                seen[row] = true;
                kept += 1;
                assert_eq!(&row_pos[3 * row..3 * row + 3], &pos[3 * s..3 * s + 3], "row {row} position");
                assert_eq!(&row_dir[4 * row..4 * row + 4], &dirs[4 * r..4 * r + 4], "row {row} direction");
            }
        }
        total += kept;
        assert_eq!(words[0], kept, "round at {first}: rows counted");
        assert_eq!(words[1], total, "rows of the chunk so far");
        assert!(seen[..kept as usize].iter().all(|s| *s), "rows are 0..{kept}");
        for (i, g) in per_group.iter().enumerate() {
            assert_eq!(&words[4 + 3 * i..7 + 3 * i], &[kept.div_ceil(*g), 1, 1], "dispatch {i}");
        }
        previous = count;
    }
    testing::assert_no_validation_messages(&ctx);
}
