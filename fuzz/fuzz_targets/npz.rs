//! The weights reader: any bytes are tensors or a typed error.
#![no_main]
libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    if let Ok(tensors) = fdscs::weights::read_npz(data) {
        for t in tensors {
            assert_eq!(t.data.len(), t.shape.iter().product::<usize>());
        }
    }
});
