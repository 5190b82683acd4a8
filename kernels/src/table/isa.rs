//! Which tier `Precision::Fast` runs on this CPU: the fastest one the CPU has,
//! capped by `FDSCS_ISA` (or the engine's option), chosen at run time so that
//! one binary (built for `x86-64-v3`, say) serves a fleet.

use crate::int8::Enc0Isa;

/// The environment variable that caps the tier: one of [`Isa::name`].
pub const ISA_ENV: &str = "FDSCS_ISA";

/// The tiers of `Precision::Fast`, slowest first (`Ord` follows speed).
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Isa {
    /// No low-precision tier: the exact fp32 path.
    Fp32,
    /// AArch64 with the dot-product extension: the int8 tiers' sums on
    /// `sdot` (`crate::int8_neon`), the other kernels NEON: the same bits as
    /// the x86 int8 tiers. (Its place in the order matters only against
    /// `Fp32`: no CPU has both it and an x86 tier.)
    NeonDot,
    /// int8 enc0 on bytes and enc1…enc3 on 16-bit pairs, summed as 16-bit
    /// pairs (`vpmaddwd`); the 3×3 layers in fp32 Winograd F(4×4, 3×3), the
    /// other layers fp32.
    Avx2,
    /// The same sums with AVX-VNNI (ymm: `vpdpbusd` for bytes, `vpdpwssd` for pairs).
    AvxVnni,
    /// enc0 with 15-bit Hamming weights (the colour bytes int8), enc1…enc3 as
    /// the int8 tiers, the 3×3 layers in bf16 Winograd F(2, 3) with
    /// AVX512-BF16's `vdpbf16ps` (`winograd_bf16.rs`). Ranked below
    /// `Avx512Vnni`, which every CPU with it has and which is faster and more
    /// exact since enc0 runs on bytes (docs/fast-path.md): it runs only when
    /// asked for (`FDSCS_ISA=avx512-bf16`).
    Avx512Bf16,
    /// The int8 tiers' sums with AVX512-VNNI (zmm; ymm on ragged ends).
    Avx512Vnni,
    /// AMX tiles: int8 enc0, bf16 convolutions (`table::amx`).
    Amx,
}

impl Isa {
    /// Every tier, fastest first.
    pub const ALL: [Isa; 7] =
        [Isa::Amx, Isa::Avx512Vnni, Isa::Avx512Bf16, Isa::AvxVnni, Isa::Avx2, Isa::NeonDot, Isa::Fp32];

    /// The name reports and `FDSCS_ISA` use.
    pub fn name(self) -> &'static str {
        match self {
            Isa::Fp32 => "fp32",
            Isa::NeonDot => "neon-dotprod",
            Isa::Avx2 => "avx2",
            Isa::AvxVnni => "avx-vnni",
            Isa::Avx512Vnni => "avx512-vnni",
            Isa::Avx512Bf16 => "avx512-bf16",
            Isa::Amx => "amx",
        }
    }

    /// The tier a name means (`None` for an unknown name).
    pub fn parse(name: &str) -> Option<Isa> {
        let name = name.trim().to_ascii_lowercase();
        Isa::ALL.into_iter().find(|i| i.name() == name)
    }

    /// Whether this CPU (and OS) runs the tier's SIMD kernels.
    pub fn available(self) -> bool {
        match self {
            Isa::Fp32 => true,
            Isa::Avx2 => Enc0Isa::Avx2.available(),
            Isa::NeonDot => Enc0Isa::NeonDot.available(),
            Isa::AvxVnni => Enc0Isa::AvxVnni.available(),
            Isa::Avx512Vnni => Enc0Isa::Avx512Vnni.available(),
            Isa::Avx512Bf16 => Enc0Isa::Avx512Vnni.available() && crate::winograd_bf16::available(),
            Isa::Amx => crate::amx::available(),
        }
    }

    /// The enc0 instruction of an int8 tier without AMX.
    pub fn enc0(self) -> Option<Enc0Isa> {
        match self {
            Isa::Avx2 => Some(Enc0Isa::Avx2),
            Isa::NeonDot => Some(Enc0Isa::NeonDot),
            Isa::AvxVnni => Some(Enc0Isa::AvxVnni),
            Isa::Avx512Vnni | Isa::Avx512Bf16 => Some(Enc0Isa::Avx512Vnni),
            Isa::Fp32 | Isa::Amx => None,
        }
    }
}

/// The cap `FDSCS_ISA` sets: `Ok(None)` unset or empty, an error line's text
/// for a name that is not a tier.
pub fn cap_from_env() -> Result<Option<Isa>, String> {
    match std::env::var(ISA_ENV) {
        Err(std::env::VarError::NotPresent) => Ok(None),
        Ok(v) if v.trim().is_empty() => Ok(None),
        Ok(v) => Isa::parse(&v).map(Some).ok_or_else(|| {
            let names: Vec<&str> = Isa::ALL.iter().map(|i| i.name()).collect();
            format!("{ISA_ENV}={v:?} is not a tier; use one of {}", names.join(", "))
        }),
        Err(std::env::VarError::NotUnicode(v)) => Err(format!("{ISA_ENV}={v:?} is not a tier")),
    }
}

/// The tier that runs under `cap`, and a note when it is not what was asked
/// for: the best tier at or below `cap` that `available` allows.
pub fn choose(cap: Option<Isa>, available: impl Fn(Isa) -> bool) -> (Isa, Option<String>) {
    let ceiling = cap.unwrap_or(Isa::Amx);
    let chosen = Isa::ALL.into_iter().find(|&i| i <= ceiling && available(i)).unwrap_or(Isa::Fp32);
    let note = match cap {
        Some(asked) if asked != chosen => {
            Some(format!("{ISA_ENV}={}: this CPU cannot run it; running {}", asked.name(), chosen.name()))
        }
        Some(_) if chosen == Isa::Fp32 => Some(format!("{ISA_ENV}=fp32: running fp32")),
        Some(_) => None,
        None if chosen == Isa::Fp32 => Some("no int8 tier on this CPU: running fp32".to_string()),
        None => None,
    };
    (chosen, note)
}
