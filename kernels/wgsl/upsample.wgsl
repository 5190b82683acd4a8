// model.md §8: nearest N and TF-1 legacy bilinear B (s = X/2, clamped neighbour) of
// the h×w half-res disparity, F = |N − B| < 1 ? B : N, cropped to H×W by dropping
// the first 2h − H rows and 2w − W columns. Scale ½ makes every weight 0 or ½.
struct Params { h: u32, w: u32, H: u32, W: u32, stride: u32, total: u32, pad0: u32, pad1: u32 }
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> disp: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = invocation(gid, p.stride);
    if (i >= p.total) { return; }
    let yy = i / p.W + (2u * p.h - p.H);
    let xx = i % p.W + (2u * p.w - p.W);
    let y0 = yy / 2u;
    let x0 = xx / 2u;
    var y1 = y0; var fy = 0.0;
    if (yy % 2u == 1u) { y1 = min(y0 + 1u, p.h - 1u); fy = 0.5; }
    var x1 = x0; var fx = 0.0;
    if (xx % 2u == 1u) { x1 = min(x0 + 1u, p.w - 1u); fx = 0.5; }
    let tl = disp[y0 * p.w + x0]; let tr = disp[y0 * p.w + x1];
    let bl = disp[y1 * p.w + x0]; let br = disp[y1 * p.w + x1];
    let top = tl + (tr - tl) * fx;
    let bottom = bl + (br - bl) * fx;
    let bil = top + (bottom - top) * fy;
    if (abs(tl - bil) < 1.0) { dst[i] = bil; } else { dst[i] = tl; }
}
