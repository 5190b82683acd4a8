// 3×3 convolution, zero padding 1, stride 1, ReLU, on the channel concatenation
// [a (ca channels), b (cb channels)] of two H×W maps (cb may be 0):
// dst[y][x][co] = relu(Σ_{dy,dx,ci} in[y+dy−1][x+dx−1][ci]·W[dy][dx][ci][co] + 2b[co]),
// taps outside the map skipped; the sum runs dy, dx, then ci (a before b).
struct Params { H: u32, W: u32, ca: u32, cb: u32, cout: u32, stride: u32, total: u32, pad: u32 }
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> a: array<f32>;
@group(0) @binding(2) var<storage, read> b: array<f32>;
@group(0) @binding(3) var<storage, read> weights: array<f32>;
@group(0) @binding(4) var<storage, read> bias2: array<f32>;
@group(0) @binding(5) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = invocation(gid, p.stride);
    if (i >= p.total) { return; }
    let co = i % p.cout;
    let px = i / p.cout;
    let y = i32(px / p.W);
    let x = i32(px % p.W);
    let cin = p.ca + p.cb;
    var acc = 0.0;
    for (var dy = 0; dy < 3; dy++) {
        let sy = y + dy - 1;
        if (sy < 0 || sy >= i32(p.H)) { continue; }
        for (var dx = 0; dx < 3; dx++) {
            let sx = x + dx - 1;
            if (sx < 0 || sx >= i32(p.W)) { continue; }
            let s = u32(sy) * p.W + u32(sx);
            let wbase = u32(dy * 3 + dx) * cin;
            for (var ci = 0u; ci < p.ca; ci++) {
                acc = fma(a[s * p.ca + ci], weights[(wbase + ci) * p.cout + co], acc);
            }
            for (var ci = 0u; ci < p.cb; ci++) {
                acc = fma(b[s * p.cb + ci], weights[(wbase + p.ca + ci) * p.cout + co], acc);
            }
        }
    }
    dst[i] = max(acc + bias2[co], 0.0);
}
