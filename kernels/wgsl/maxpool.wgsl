// 2×2 max-pool, stride 2, VALID: dst[y][x][c] = max of in[2y..2y+1][2x..2x+1][c].
struct Params { H: u32, W: u32, C: u32, stride: u32, total: u32, pad0: u32, pad1: u32, pad2: u32 }
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> input: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = invocation(gid, p.stride);
    if (i >= p.total) { return; }
    let c = i % p.C;
    let px = i / p.C;
    let ow = p.W / 2u;
    let y = px / ow;
    let x = px % ow;
    let at = ((2u * y) * p.W + 2u * x) * p.C + c;
    let row = p.W * p.C;
    dst[i] = max(max(input[at], input[at + p.C]), max(input[at + row], input[at + row + p.C]));
}
