// model.md §4: normalised matching costs of rows row0 .. row0 + rows (a band, so the
// volume never exceeds one storage binding), index (pixel·128 + d)·3 + k.
// x >= d: lx = x, rx = x − d; else lx = min(d, w−1), rx = max(lx − d, 0).
struct Params { h: u32, w: u32, row0: u32, stride: u32, total: u32, pad0: u32, pad1: u32, pad2: u32 }
@group(0) @binding(0) var<uniform> p: Params;
@group(0) @binding(1) var<storage, read> census_l: array<u32>;
@group(0) @binding(2) var<storage, read> census_r: array<u32>;
@group(0) @binding(3) var<storage, read> yuv_l: array<f32>;
@group(0) @binding(4) var<storage, read> yuv_r: array<f32>;
@group(0) @binding(5) var<storage, read_write> cv: array<f32>;

@compute @workgroup_size(64)
fn main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = invocation(gid, p.stride);
    if (i >= p.total) { return; }
    let d = i % 128u;
    let px = i / 128u;            // pixel within the band
    let y = p.row0 + px / p.w;
    let x = px % p.w;
    var lx = x;
    var rx = 0u;
    if (x >= d) { rx = x - d; } else { lx = min(d, p.w - 1u); rx = max(lx, d) - d; }
    let l = y * p.w + lx;
    let r = y * p.w + rx;
    let hamming = f32(countOneBits(census_l[l] ^ census_r[r]));
    let du = abs(yuv_l[l * 3u + 1u] - yuv_r[r * 3u + 1u]);
    let dv = abs(yuv_l[l * 3u + 2u] - yuv_r[r * 3u + 2u]);
    cv[i * 3u + 0u] = (hamming - 11.08282948) * 0.1949711;
    cv[i * 3u + 1u] = (du - 0.02175535) * 35.91432953;
    cv[i * 3u + 2u] = (dv - 0.02679042) * 26.79782867;
}
