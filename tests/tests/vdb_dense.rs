//! Voxel values equal OpenVDB's: every voxel of the dense dumps against point lookups, and
//! trilinear samples at random points against a reference trilinear over the dump.

use std::path::{Path, PathBuf};

use brume_vdb::{FloatGrid, IVec3, VdbFile, Vec3};
use serde_json::Value;

fn assets() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/assets")
}

struct Dump {
    lo: IVec3,
    shape: IVec3,
    data: Vec<f32>,
    background: f32,
}

impl Dump {
    fn load(stem: &str) -> Dump {
        let meta: Value =
            serde_json::from_str(&std::fs::read_to_string(assets().join(format!("{stem}.density.json"))).expect("json")).expect("json");
        let ivec = |v: &Value| {
            let a: Vec<i32> = v
                .as_array()
                .expect("array")
                .iter()
                .map(|x| x.as_i64().expect("int") as i32)
                .collect();
            IVec3::new(a[0], a[1], a[2])
        };
        let bytes = std::fs::read(assets().join(format!("{stem}.density.f32"))).expect("dump");
        let data: Vec<f32> = bytes
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let shape = ivec(&meta["shape"]);
        assert_eq!(data.len() as i32, shape.x * shape.y * shape.z);
        Dump {
            lo: ivec(&meta["index_min"]),
            shape,
            data,
            background: meta["background"].as_f64().expect("bg") as f32,
        }
    }

    fn value(&self, ijk: IVec3) -> f32 {
        let d = ijk - self.lo;
        if d.cmplt(IVec3::ZERO).any() || d.cmpge(self.shape).any() {
            return self.background;
        }
        self.data[((d.x * self.shape.y + d.y) * self.shape.z + d.z) as usize]
    }

    fn trilinear(&self, p: Vec3) -> f32 {
        let base = p.floor();
        let f = p - base;
        let b = base.as_ivec3();
        let mut sum = 0.0f64;
        for corner in 0..8 {
            let d = IVec3::new(corner >> 2 & 1, corner >> 1 & 1, corner & 1);
            let w = |t: f32, bit: i32| if bit == 1 { t as f64 } else { 1.0 - t as f64 };
            sum += w(f.x, d.x) * w(f.y, d.y) * w(f.z, d.z) * self.value(b + d) as f64;
        }
        sum as f32
    }
}

/// A small fixed-seed generator (xorshift64*).
struct Rng(u64);
impl Rng {
    fn unit(&mut self) -> f32 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 40) as f32 / (1u64 << 24) as f32
    }
}

fn check(stem: &str) {
    let file = VdbFile::open(&assets().join(format!("{stem}.vdb"))).expect("opens");
    let grid: FloatGrid = file.read_float_grid("density").expect("density");
    let dump = Dump::load(stem);
    let mut accessor = grid.accessor();
    let mut n_voxels = 0;
    for i in dump.lo.x - 1..=dump.lo.x + dump.shape.x {
        for j in dump.lo.y - 1..=dump.lo.y + dump.shape.y {
            for k in dump.lo.z - 1..=dump.lo.z + dump.shape.z {
                let ijk = IVec3::new(i, j, k);
                let want = dump.value(ijk);
                assert_eq!(grid.value(ijk).to_bits(), want.to_bits(), "{stem} value at {ijk}");
                assert_eq!(accessor.value(ijk).to_bits(), want.to_bits(), "{stem} accessor at {ijk}");
                n_voxels += 1;
            }
        }
    }
    assert!(n_voxels > 20_000, "{stem}: {n_voxels}");
    let mut rng = Rng(0x5EED_0000 + stem.len() as u64);
    let lo = dump.lo.as_vec3() - Vec3::splat(2.0);
    let size = dump.shape.as_vec3() + Vec3::splat(4.0);
    for _ in 0..50_000 {
        let p = lo + Vec3::new(rng.unit(), rng.unit(), rng.unit()) * size;
        let want = dump.trilinear(p);
        let got = grid.sample_trilinear(p);
        let got_accessor = accessor.sample_trilinear(p);
        assert!(
            (got - want).abs() <= 1e-5 * want.abs().max(1.0),
            "{stem} trilinear at {p}: {got} vs {want}"
        );
        assert_eq!(got.to_bits(), got_accessor.to_bits(), "{stem}: accessor and grid differ at {p}");
    }
}

#[test]
fn cloud_matches_dense_dump() {
    check("cloud");
}

#[test]
fn affine_matches_dense_dump() {
    check("affine_dev");
}

#[test]
fn blender_half_matches_dense_dump() {
    check("blender_smoke_dev");
}

#[test]
fn half_cloud_is_close_to_float_cloud() {
    let full = VdbFile::open(&assets().join("cloud.vdb"))
        .expect("opens")
        .read_float_grid("density")
        .expect("grid");
    let half = VdbFile::open(&assets().join("cloud_half.vdb"))
        .expect("opens")
        .read_float_grid("density")
        .expect("grid");
    let (lo, hi) = full.active_index_bbox().expect("bbox");
    for i in lo.x..=hi.x {
        for j in lo.y..=hi.y {
            for k in lo.z..=hi.z {
                let ijk = IVec3::new(i, j, k);
                let (a, b) = (full.value(ijk), half.value(ijk));
                assert!((a - b).abs() <= 1e-3 * a.abs().max(1e-4), "{ijk}: {a} vs half {b}");
            }
        }
    }
}

#[test]
fn world_sampling_goes_through_the_transform() {
    let grid = VdbFile::open(&assets().join("affine_dev.vdb"))
        .expect("opens")
        .read_float_grid("density")
        .expect("grid");
    let mut accessor = grid.accessor();
    let ijk = Vec3::new(20.25, 80.5, -10.75);
    let world = grid.index_to_world().transform_point3(ijk.as_dvec3());
    let a = grid.sample_trilinear(ijk);
    assert!((grid.sample_world(world) - a).abs() < 1e-5);
    assert!((accessor.sample_world(world) - a).abs() < 1e-5);
}
