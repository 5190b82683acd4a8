// Learned upsampling: q = relu(1×1 conv to 4n channels + 2b) on an h×w×cin map,
// then TF depth_to_space(2), DCR order: dst[2y+i][2x+j][c] = q[y][x][(2i+j)·n + c].
// One invocation per output element of the 2h×2w×n map.
struct Params { h: u32, w: u32, cin: u32, n: u32, stride: u32, total: u32, pad0: u32, pad1: u32 }
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> input: array<f32>;
@group(0) @binding(2) var<storage, read> weights: array<f32>;
@group(0) @binding(3) var<storage, read> bias2: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = invocation(gid, p.stride);
    if (i >= p.total) { return; }
    let c = i % p.n;
    let opx = i / p.n;
    let oy = opx / (2u * p.w);
    let ox = opx % (2u * p.w);
    let co = (2u * (oy % 2u) + (ox % 2u)) * p.n + c;
    let cout = 4u * p.n;
    let base = ((oy / 2u) * p.w + ox / 2u) * p.cin;
    var acc = 0.0;
    for (var ci = 0u; ci < p.cin; ci++) {
        acc = fma(input[base + ci], weights[ci * cout + co], acc);
    }
    dst[i] = max(acc + bias2[co], 0.0);
}
