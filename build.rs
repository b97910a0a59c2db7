//! Build script: a hash of the ground-truth renderer's source code, so that `sssfit reproduce` can key
//! its cache of rendered observations by the code that made them.

use std::hash::Hasher;

/// FNV-1a, 64 bits: stable across builds and platforms (std's hasher is not guaranteed to be).
struct Fnv(u64);

impl Hasher for Fnv {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for b in bytes {
            self.0 ^= *b as u64;
            self.0 = self.0.wrapping_mul(0x100_0000_01b3);
        }
    }
}

fn main() {
    let dir = std::path::Path::new("src/render");
    println!("cargo:rerun-if-changed=src/render");
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .map(|d| d.filter_map(Result::ok).map(|e| e.path()).collect())
        .unwrap_or_default();
    files.sort();
    let mut h = Fnv(0xcbf2_9ce4_8422_2325);
    for f in &files {
        println!("cargo:rerun-if-changed={}", f.display());
        h.write(
            f.file_name()
                .map(|n| n.as_encoded_bytes())
                .unwrap_or_default(),
        );
        h.write(&std::fs::read(f).unwrap_or_default());
    }
    println!("cargo:rustc-env=SSSFIT_RENDER_HASH={:016x}", h.finish());
}
