// model.md §3: 5×5 census of Y (channel 0 of an h×w×3 map): neighbours row by row,
// centre skipped; after each, code |= (inside && Y[c] >= Y[n]); code <<= 1.
struct Params { h: u32, w: u32, stride: u32, total: u32 }
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> yuv: array<f32>;
@group(0) @binding(2) var<storage, read_write> codes: array<u32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = invocation(gid, p.stride);
    if (i >= p.total) { return; }
    let y = i32(i / p.w);
    let x = i32(i % p.w);
    let centre = yuv[i * 3u];
    var code = 0u;
    for (var dy = -2; dy <= 2; dy++) {
        for (var dx = -2; dx <= 2; dx++) {
            if (dy == 0 && dx == 0) { continue; }
            let ny = y + dy;
            let nx = x + dx;
            let inside = ny >= 0 && nx >= 0 && ny < i32(p.h) && nx < i32(p.w);
            if (inside && centre >= yuv[(u32(ny) * p.w + u32(nx)) * 3u]) { code = code | 1u; }
            code = code << 1u;
        }
    }
    codes[i] = code;
}
