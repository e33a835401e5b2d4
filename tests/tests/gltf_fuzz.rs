//! Mutation fuzzing of the glTF loader: thousands of bit flips, byte overwrites and
//! truncations of the shared assets must give `Ok` or `Err`, never a panic.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::Path;

use brume_scene::gltf::load_gltf;
use brume_tests::{scratch_dir, shared};
use glam::DMat4;

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

fn mutate(rng: &mut Rng, original: &[u8]) -> Vec<u8> {
    let mut bytes = original.to_vec();
    match rng.below(4) {
        0 => bytes.truncate(rng.below(bytes.len())),
        1 => {
            for _ in 0..1 + rng.below(4) {
                let at = rng.below(bytes.len());
                bytes[at] ^= 1 << rng.below(8);
            }
        }
        2 => {
            // Overwrite with values that hit edge cases: 0, 0xFF, digits (in JSON text).
            let at = rng.below(bytes.len());
            bytes[at] = [0u8, 0xFF, b'9', b'-', b'"', 0x7F][rng.below(6)];
        }
        _ => {
            // A 4-byte little-endian overwrite (lengths, offsets, floats in binaries).
            let at = rng.below(bytes.len().saturating_sub(4));
            let value = [u32::MAX, 0x8000_0000, 0x7FC0_0000, 1 << 20, 0][rng.below(5)];
            if at + 4 <= bytes.len() {
                bytes[at..at + 4].copy_from_slice(&value.to_le_bytes());
            }
        }
    }
    bytes
}

fn survives(path: &Path) -> Result<(), String> {
    match catch_unwind(AssertUnwindSafe(|| load_gltf(path, DMat4::IDENTITY, None, "meshes[0]"))) {
        Ok(_) => Ok(()),
        Err(panic) => {
            let message = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()));
            Err(message.unwrap_or_default())
        }
    }
}

#[test]
fn mutated_assets_never_panic() {
    let dir = scratch_dir("gltf_fuzz");
    let glb = std::fs::read(shared("assets/suzanne.glb")).expect("read");
    let floor = std::fs::read(shared("assets/floor.gltf")).expect("read");
    let floor_bin = std::fs::read(shared("assets/floor.bin")).expect("read");
    let emitter = std::fs::read(shared("assets/emitter.gltf")).expect("read");
    let mut rng = Rng(0x5EED_1234_ABCD_0001);
    let mut panics = Vec::new();
    let mut runs = 0;
    for round in 0..3000 {
        // Each round mutates one file; floor.gltf's buffer lives beside it.
        std::fs::write(dir.join("floor.bin"), &floor_bin).expect("write");
        let (name, bytes) = match round % 4 {
            0 => ("suzanne.glb", mutate(&mut rng, &glb)),
            1 => ("floor.gltf", mutate(&mut rng, &floor)),
            2 => {
                std::fs::write(dir.join("floor.bin"), mutate(&mut rng, &floor_bin)).expect("write");
                ("floor.gltf", floor.clone())
            }
            _ => ("emitter.gltf", mutate(&mut rng, &emitter)),
        };
        let path = dir.join(name);
        std::fs::write(&path, &bytes).expect("write");
        runs += 1;
        if let Err(message) = survives(&path) {
            let kept = dir.join(format!("panic_{round}_{name}"));
            std::fs::write(&kept, &bytes).ok();
            panics.push(format!("{}: {message}", kept.display()));
        }
    }
    assert!(
        panics.is_empty(),
        "{} of {runs} mutations panicked:\n{}",
        panics.len(),
        panics.join("\n")
    );
}
