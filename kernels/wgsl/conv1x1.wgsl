// 1×1 convolution: dst[p][co] = ε(Σ_ci in[p][ci]·W[ci][co] + 2b[co]) for
// pixels p < pixels, reading from element in_off and writing from out_off
// (so bands of a map can be addressed). ε: 0 ReLU, 1 linear, 2 relu(x + offset).
// W is HWIO [cin][cout]; bias2 already holds 2·b.
struct Params { pixels: u32, cin: u32, cout: u32, in_off: u32, out_off: u32, epilogue: u32, offset: f32, stride: u32, total: u32, pad0: u32, pad1: u32, pad2: u32 }
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> input: array<f32>;
@group(0) @binding(2) var<storage, read> weights: array<f32>;
@group(0) @binding(3) var<storage, read> bias2: array<f32>;
@group(0) @binding(4) var<storage, read_write> dst: array<f32>;

fn epilogue(v: f32) -> f32 {
    if (p.epilogue == 0u) { return max(v, 0.0); }
    if (p.epilogue == 1u) { return v; }
    return max(v + p.offset, 0.0);
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = invocation(gid, p.stride);
    if (i >= p.total) { return; }
    let px = i / p.cout;
    let co = i % p.cout;
    var acc = 0.0;
    let base = p.in_off + px * p.cin;
    for (var ci = 0u; ci < p.cin; ci++) {
        acc = fma(input[base + ci], weights[ci * p.cout + co], acc);
    }
    dst[p.out_off + i] = epilogue(acc + bias2[co]);
}
