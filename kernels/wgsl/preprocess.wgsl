// model.md §1–2: half resolution (odd sizes duplicate row 0 / column 0, 2×2 mean as
// ((tl + tr) + bl) + br then / 4 of u8 · f32(1/255)), then `mode` 0: YUV by the
// FMA chain fma(B, K2, fma(G, K1, R·K0)), correctly rounded (`fma_exact`);
// mode 1: lrl = 2·half − 1.
// Output h×w×3, HWC. The RGB input is packed bytes, four to a u32.
struct Params { H: u32, W: u32, h: u32, w: u32, mode: u32, stride: u32, total: u32, pad: u32 }
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> rgb: array<u32>;
// u8 · f32(1/255) for every byte value, computed by the host: a table load,
// unlike a multiply, cannot be contracted into the following additions (SPIR-V
// lets drivers fuse a*b + c), so the mean matches the CPU bit for bit.
@group(0) @binding(2) var<storage, read> to_unit: array<f32>;
@group(0) @binding(3) var<storage, read_write> dst: array<f32>;

fn byte_at(i: u32) -> f32 {
    return to_unit[(rgb[i / 4u] >> (8u * (i % 4u))) & 0xffu];
}

fn src(i: u32, k: u32, odd: bool) -> u32 {
    let padded = 2u * i + k;
    if (odd) { return max(padded, 1u) - 1u; }
    return padded;
}

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = invocation(gid, p.stride);
    if (i >= p.total) { return; }
    let y = i / p.w;
    let x = i % p.w;
    let oh = (p.H % 2u) == 1u;
    let ow = (p.W % 2u) == 1u;
    let y0 = src(y, 0u, oh);
    let y1 = src(y, 1u, oh);
    let x0 = src(x, 0u, ow);
    let x1 = src(x, 1u, ow);
    var mean: array<f32, 3>;
    for (var c = 0u; c < 3u; c++) {
        let tl = byte_at((y0 * p.W + x0) * 3u + c);
        let tr = byte_at((y0 * p.W + x1) * 3u + c);
        let bl = byte_at((y1 * p.W + x0) * 3u + c);
        let br = byte_at((y1 * p.W + x1) * 3u + c);
        mean[c] = (((tl + tr) + bl) + br) / 4.0;
    }
    if (p.mode == 1u) {
        for (var c = 0u; c < 3u; c++) { dst[i * 3u + c] = 2.0 * mean[c] - 1.0; }
        return;
    }
    let r = mean[0]; let g = mean[1]; let b = mean[2];
    dst[i * 3u + 0u] = fma_exact(b, 0.114, fma_exact(g, 0.587, r * 0.299));
    dst[i * 3u + 1u] = fma_exact(b, 0.43601035, fma_exact(g, -0.28886916, r * -0.14714119));
    dst[i * 3u + 2u] = fma_exact(b, -0.10001026, fma_exact(g, -0.51496512, r * 0.61497538));
}
