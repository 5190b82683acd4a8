//! In-cache throughput of the 1×1 and 3×3 kernels (compute-bound rate of the micro-kernel).
use fdscs_kernels::{Concat, ConvWeights, Epilogue, conv1x1, conv3x3};
use std::time::Instant;

fn main() {
    let (cin, cout, pixels) = (
        std::env::args().nth(1).map_or(384, |a| a.parse().unwrap()),
        192,
        std::env::args().nth(2).map_or(32, |a| a.parse().unwrap()),
    );
    let w = ConvWeights::new(1, 1, cin, cout, &vec![0.01; cin * cout], &vec![0.0; cout]);
    let x = vec![0.5f32; pixels * cin];
    let mut out = vec![0.0f32; pixels * cout];
    let reps = 20000;
    let t = Instant::now();
    for _ in 0..reps {
        conv1x1::conv1x1(&x, pixels, &w, Epilogue::Relu, &mut out);
        std::hint::black_box(&out);
    }
    let s = t.elapsed().as_secs_f64();
    println!("conv1x1 384->192 x32 px: {:.1} GMAC/s", (reps * pixels * cin * cout) as f64 / s / 1e9);
    let cin3: usize = std::env::args().nth(3).map_or(32, |a| a.parse().unwrap());
    let cout3: usize = std::env::args().nth(4).map_or(32, |a| a.parse().unwrap());
    let h3: usize = std::env::args().nth(5).map_or(4, |a| a.parse().unwrap());
    let (h, wd, cin, cout) = (h3, 624, cin3, cout3);
    let w = ConvWeights::new(3, 3, cin, cout, &vec![0.01; 9 * cin * cout], &vec![0.0; cout]);
    let huge = std::env::var("HUGE").is_ok();
    let alloc = |n: usize, v: f32| {
        let mut b: Vec<f32> = Vec::with_capacity(n + 1024 * 1024);
        if huge {
            let p = b.as_mut_ptr() as usize;
            let aligned = (p + (2 << 20) - 1) & !((2 << 20) - 1);
            unsafe { libc::madvise(aligned as *mut libc::c_void, (n * 4) & !((2 << 20) - 1), libc::MADV_HUGEPAGE) };
        }
        b.resize(n, v);
        b
    };
    let x = alloc(h * wd * cin, 0.5);
    let mut out = alloc(h * wd * cout, 0.0);
    let reps = 1200 / h;
    let t = Instant::now();
    for _ in 0..reps {
        conv3x3::conv3x3(Concat::single(&x, cin), h, wd, &w, Epilogue::Relu, &mut out, 0);
        std::hint::black_box(&out);
    }
    let s = t.elapsed().as_secs_f64();
    println!("conv3x3 32->32 4x624: {:.1} GMAC/s", (reps * h * wd * 9 * cin * cout) as f64 / s / 1e9);
}
