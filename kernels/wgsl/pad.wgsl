// model.md §6: reflect padding (no edge repeat) of [a (ca ch), b (cb ch)] from h×w
// to ph×pw, `top`/`left` rows/columns before: dst[Y][X] = in[refl(Y−top)][refl(X−left)].
struct Params { h: u32, w: u32, ph: u32, pw: u32, top: u32, left: u32, ca: u32, cb: u32, stride: u32, total: u32, pad0: u32, pad1: u32 }
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;

fn mirror(i: i32, n: u32) -> u32 {
    var r = i;
    if (r < 0) { r = -r; }
    if (r >= i32(n)) { r = 2 * (i32(n) - 1) - r; }
    return u32(r);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = invocation(gid, p.stride);
    if (i >= p.total) { return; }
    let c = p.ca + p.cb;
    let ch = i % c;
    let px = i / c;
    let y = mirror(i32(px / p.pw) - i32(p.top), p.h);
    let x = mirror(i32(px % p.pw) - i32(p.left), p.w);
    let s = y * p.w + x;
    if (ch < p.ca) { dst[i] = a[s * p.ca + ch]; } else { dst[i] = b[s * p.cb + ch - p.ca]; }
}
