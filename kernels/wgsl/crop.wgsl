// Crop rows top..top+h and columns left..left+w of a ph×pw×C map into h×w×C.
struct Params { h: u32, w: u32, pw: u32, top: u32, left: u32, C: u32, stride: u32, total: u32 }
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> input: array<f32>;
@group(0) @binding(2) var<storage, read_write> dst: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = invocation(gid, p.stride);
    if (i >= p.total) { return; }
    let c = i % p.C;
    let px = i / p.C;
    let y = px / p.w + p.top;
    let x = px % p.w + p.left;
    dst[i] = input[(y * p.pw + x) * p.C + c];
}
