// Shared by every fdscs compute shader (prepended by the host).
// Binding convention: 0 = params (uniform, u32 words), 1..k = read-only inputs,
// k+1 = the output. Invocations are laid out in 2-D to stay under 65,535
// workgroups a dimension: index = gid.x + gid.y * params.stride.
const WG: u32 = 64u;

fn invocation(gid: vec3<u32>, stride: u32) -> u32 {
    return gid.x + gid.y * stride;
}

// A correctly rounded fused multiply-add, in integer arithmetic. WGSL's fma()
// may round twice (Mesa's lavapipe does), and float error-free transforms are
// not safe from the driver's algebraic rewrites, but bit-exact YUV — and so
// census codes — needs one rounding. Operands are finite; the result must be a
// normal float (true for the YUV chain: |terms| ≥ 1e-5 or exactly 0).
// 64-bit integers are vec2<u32>(hi, lo).

fn u64_shl(x: vec2<u32>, n: u32) -> vec2<u32> {
    if (n == 0u) { return x; }
    if (n >= 32u) { return vec2<u32>(x.y << (n - 32u), 0u); }
    return vec2<u32>((x.x << n) | (x.y >> (32u - n)), x.y << n);
}

// Shift right by n, OR-ing every bit shifted out into the lowest bit ("sticky").
fn u64_shr_sticky(x: vec2<u32>, n: u32) -> vec2<u32> {
    if (n == 0u) { return x; }
    if (n >= 64u) { return vec2<u32>(0u, select(0u, 1u, (x.x | x.y) != 0u)); }
    var r: vec2<u32>;
    var lost: u32;
    if (n >= 32u) {
        r = vec2<u32>(0u, x.x >> (n - 32u));
        lost = x.y | select(x.x << (64u - n), 0u, n == 32u);
    } else {
        r = vec2<u32>(x.x >> n, (x.y >> n) | (x.x << (32u - n)));
        lost = x.y << (32u - n);
    }
    return vec2<u32>(r.x, r.y | select(0u, 1u, lost != 0u));
}

fn u64_add(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    let lo = a.y + b.y;
    return vec2<u32>(a.x + b.x + select(0u, 1u, lo < a.y), lo);
}

fn u64_sub(a: vec2<u32>, b: vec2<u32>) -> vec2<u32> {
    return vec2<u32>(a.x - b.x - select(0u, 1u, a.y < b.y), a.y - b.y);
}

fn u64_less(a: vec2<u32>, b: vec2<u32>) -> bool {
    return a.x < b.x || (a.x == b.x && a.y < b.y);
}

// Exact product of two 24-bit integers.
fn mul24(a: u32, b: u32) -> vec2<u32> {
    let al = a & 0xFFFFu; let ah = a >> 16u;
    let bl = b & 0xFFFFu; let bh = b >> 16u;
    let mid = al * bh + ah * bl;
    let ll = al * bl;
    let lo = ll + ((mid & 0xFFFFu) << 16u);
    return vec2<u32>(ah * bh + (mid >> 16u) + select(0u, 1u, lo < ll), lo);
}

fn fma_exact(a: f32, b: f32, c: f32) -> f32 {
    if (a == 0.0 || b == 0.0) { return c; }
    if (c == 0.0) { return a * b; }
    let ab = bitcast<u32>(a); let bb = bitcast<u32>(b); let cb = bitcast<u32>(c);
    // value = m · 2^e with m the 24-bit significand (normal operands).
    let ea = i32((ab >> 23u) & 0xFFu) - 150; let ma = (ab & 0x7FFFFFu) | 0x800000u;
    let eb = i32((bb >> 23u) & 0xFFu) - 150; let mb = (bb & 0x7FFFFFu) | 0x800000u;
    let ec = i32((cb >> 23u) & 0xFFu) - 150; let mc = (cb & 0x7FFFFFu) | 0x800000u;
    let product_negative = ((ab ^ bb) >> 31u) == 1u;
    let c_negative = (cb >> 31u) == 1u;
    // Both magnitudes with their top bit at bit 62 (47 + 15, 23 + 39).
    var p = u64_shl(mul24(ma, mb), 15u);
    var ep = ea + eb - 15;
    if ((p.x >> 30u) == 0u) { p = u64_shl(p, 1u); ep = ep - 1; } // the 48-bit product may have 47 bits
    var q = u64_shl(vec2<u32>(0u, mc), 39u);
    var eq = ec - 39;
    // Align the smaller exponent to the larger, jamming lost bits into a sticky bit.
    var e = ep;
    if (ep >= eq) { q = u64_shr_sticky(q, u32(ep - eq)); } else { p = u64_shr_sticky(p, u32(eq - ep)); e = eq; }
    var r: vec2<u32>;
    var negative: bool;
    if (product_negative == c_negative) {
        r = u64_add(p, q); negative = c_negative;
    } else if (u64_less(p, q)) {
        r = u64_sub(q, p); negative = c_negative;
    } else {
        r = u64_sub(p, q); negative = product_negative;
    }
    if (r.x == 0u && r.y == 0u) { return 0.0; }
    // Top bit position t (0..63); keep 24 bits, round to nearest, ties to even.
    // (Alignment losses are jammed into bit 0, far below the rounding point, so
    // a remainder of exactly one half is a true tie.)
    var t: u32;
    if (r.x != 0u) { t = 63u - countLeadingZeros(r.x); } else { t = 31u - countLeadingZeros(r.y); }
    var m: u32;
    if (t >= 24u) {
        let shift = t - 23u;
        let top = u64_shr_plain(r, shift);
        let remainder = u64_sub(r, u64_shl(top, shift));
        let half = u64_shl(vec2<u32>(0u, 1u), shift - 1u);
        m = top.y;
        if (u64_less(half, remainder) || (remainder.x == half.x && remainder.y == half.y && (m & 1u) == 1u)) {
            m = m + 1u;
        }
    } else {
        m = r.y << (23u - t);
    }
    var exponent = e + i32(t);
    if (m == 0x1000000u) { m = m >> 1u; exponent = exponent + 1; }
    let biased = exponent + 127;
    if (biased <= 0 || biased >= 255) { return a * b + c; } // outside the normal range: not reached here
    let bits = (select(0u, 0x80000000u, negative)) | (u32(biased) << 23u) | (m & 0x7FFFFFu);
    return bitcast<f32>(bits);
}

fn u64_shr_plain(x: vec2<u32>, n: u32) -> vec2<u32> {
    if (n == 0u) { return x; }
    if (n >= 64u) { return vec2<u32>(0u, 0u); }
    if (n >= 32u) { return vec2<u32>(0u, x.x >> (n - 32u)); }
    return vec2<u32>(x.x >> n, (x.y >> n) | (x.x << (32u - n)));
}
