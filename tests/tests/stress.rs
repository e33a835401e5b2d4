//! Numerical stability: a stress suite the renderer survives. Each case is a small scene
//! built here, rendered at low resolution; "survives" means no panic, no hang (every loop
//! is bounded by construction: Russian roulette, finite majorant segments), no NaN/Inf
//! pixel, and the closed form where one exists. Each case prints its render statistics so
//! a regression shows. `BRUME_SLOW_TESTS=1` renders larger images with more samples.

use brume_render::{RenderOutput, RenderStats, VolPath, render};
use brume_tests::stats::z_test;
use brume_tests::{asset, build_toml, density_integral};

fn slow() -> bool {
    std::env::var_os("BRUME_SLOW_TESTS").is_some_and(|v| v != "0")
}

fn spp() -> u32 {
    if slow() { 64 } else { 8 }
}

fn film() -> String {
    let (w, h) = if slow() { (64, 48) } else { (32, 24) };
    format!("[film]\nwidth = {w}\nheight = {h}\nspp = {}\nseed = 11\n", spp())
}

/// Renders, checks every pixel is finite, prints the statistics.
fn survive(name: &str, toml: &str) -> (brume_scene::build::BuiltScene, RenderOutput) {
    let text = format!("{}\n{toml}", film())
        .replace("BOX", &asset("box.vdb"))
        .replace("CLOUD", &asset("cloud.vdb"))
        .replace("FLOOR", &asset("floor.gltf"));
    let built = build_toml(name, &text);
    let out = render(&built.scene, &VolPath::new(built.integrator.max_depth), &built.settings, &|_| {});
    report(name, &out.stats);
    for (i, p) in out.rgba.iter().enumerate() {
        assert!(p.iter().all(|v| v.is_finite()), "{name}: pixel {i} is {p:?}");
    }
    assert_eq!(out.stats.nonfinite_samples, 0, "{name}: non-finite samples");
    (built, out)
}

fn report(name: &str, s: &RenderStats) {
    let per_sample = (s.real_collisions + s.null_collisions + s.shadow_collisions) as f64 / s.camera_samples.max(1) as f64;
    eprintln!(
        "stress {name}: real {} null {} ({:.2}/real) shadow rays {} shadow collisions {} → {per_sample:.1} lookups/sample; non-finite voxels {}",
        s.real_collisions,
        s.null_collisions,
        s.null_per_real(),
        s.shadow_rays,
        s.shadow_collisions,
        s.nonfinite_voxels
    );
}

const CAMERA: &str = r#"
[camera]
position = [0.0, 0.5, 3.0]
look_at = [0.0, 0.5, 0.0]
up = [0.0, 1.0, 0.0]
fov_y = 30.0
"#;

/// Pure absorber at density scales from 1e-6 to 1e6 per metre: the image mean matches
/// env·mean(exp(−k∫density)) over the pixel centres' rays to within the noise, and the
/// work per sample stays bounded (the majorant follows the density, so huge sigma_t means
/// an early real collision, not millions of null ones).
#[test]
fn density_scale_extremes() {
    for k in [1e-6, 1e-2, 1.0, 1e2, 1e4, 1e6] {
        let (built, out) = survive(
            &format!("density_{k:e}"),
            &format!(
                "{CAMERA}\n[integrator]\nmax_depth = 16\n[environment]\nradiance = [1.0, 1.0, 1.0]\n[[volumes]]\nfile = \"BOX\"\ndensity_scale = {k}\nalbedo = [0.0, 0.0, 0.0]\n"
            ),
        );
        let s = out.stats;
        let lookups = (s.real_collisions + s.null_collisions) as f64 / s.camera_samples as f64;
        assert!(lookups < 20.0, "k = {k}: {lookups} collisions per camera sample");
        // Expected image mean from the exact optical depth at pixel centres (the absorber
        // is smooth but for its faces; compare the mean with a loose tolerance there).
        let medium = &built.scene.media[0];
        let (w, h) = (out.width, out.height);
        let mut expect = 0.0;
        for y in 0..h {
            for x in 0..w {
                let ray = built.scene.camera.generate_ray(x, y, 0.5, 0.5);
                expect += (-k * density_integral(medium, &ray, 0.0, f64::INFINITY)).exp();
            }
        }
        expect /= f64::from(w * h);
        let mean: f64 = out.rgba.iter().map(|p| f64::from(p[0])).sum::<f64>() / f64::from(w * h);
        let se = (mean * (1.0 - mean) / f64::from(w * h * spp())).sqrt();
        assert!((mean - expect).abs() < 5.0 * se + 0.02, "k = {k}: mean {mean} vs {expect}");
    }
}

/// A volume 1e5 m from the origin, and a box with 1e-5 m voxels: both must render the
/// same image as the unit box at the origin (all geometry is f64, marching is in the
/// grid's local frame).
#[test]
fn far_away_and_tiny_voxels_match_the_unit_box() {
    let scene = |name: &str, offset: f64, scale: f64| {
        let cam = format!(
            "[camera]\nposition = [{o}, {cy}, {cz}]\nlook_at = [{o}, {cy}, {o2}]\nup = [0.0, 1.0, 0.0]\nfov_y = 30.0\n",
            o = offset,
            cy = offset + 0.5 * scale,
            cz = offset + 3.0 * scale,
            o2 = offset
        );
        survive(
            name,
            &format!(
                "{cam}\n[integrator]\nmax_depth = 8\n[environment]\nradiance = [0.6, 0.7, 0.8]\n[[lights]]\nkind = \"directional\"\ndirection = [-0.3, -1.0, -0.4]\nirradiance = [2.0, 2.0, 2.0]\n[[volumes]]\nfile = \"BOX\"\ndensity_scale = {k}\nalbedo = [0.8, 0.8, 0.8]\nanisotropy = 0.4\ntransform = {{ translate = [{offset}, {offset}, {offset}], scale = {scale} }}\n",
                k = 3.0 / scale
            ),
        )
        .1
    };
    let unit = scene("unit_box", 0.0, 1.0);
    for (name, offset, scale) in [("far_box", 1e5, 1.0), ("tiny_box", 0.0, 6.4e-4)] {
        let other = scene(name, offset, scale);
        let (mut a, mut va, mut b, mut vb) = (vec![], vec![], vec![], vec![]);
        for i in 0..unit.rgba.len() {
            for c in 0..3 {
                a.push(f64::from(other.rgba[i][c]));
                va.push(f64::from(other.variance[i][c]));
                b.push(f64::from(unit.rgba[i][c]));
                vb.push(f64::from(unit.variance[i][c]));
            }
        }
        let va = robust(&va, unit.width as usize, unit.height as usize);
        let vb = robust(&vb, unit.width as usize, unit.height as usize);
        let zt = z_test(&a, &va, &b, &vb, 0.01, 1e-4);
        eprintln!("stress {name} vs unit box: {zt:?}");
        assert!(zt.pass(), "{name}: {zt:?}");
    }
}

fn robust(v: &[f64], w: usize, h: usize) -> Vec<f64> {
    let px: Vec<[f32; 3]> = v.chunks(3).map(|c| [c[0] as f32, c[1] as f32, c[2] as f32]).collect();
    brume_compare::robust_variance(&px, w, h)
        .iter()
        .flat_map(|p| p.map(f64::from))
        .collect()
}

/// The camera inside a volume, a point light inside it, and a point light exactly on a
/// voxel face (x = 0.5 is the box's face, a half-integer plane of its index space).
#[test]
fn camera_and_lights_inside_the_volume() {
    survive(
        "camera_inside",
        "[camera]\nposition = [0.1, 0.5, 0.2]\nlook_at = [0.0, 0.5, -1.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 90.0\n[integrator]\nmax_depth = 16\n[environment]\nradiance = [0.5, 0.5, 0.5]\n[[lights]]\nkind = \"point\"\nposition = [0.0, 0.5, 0.0]\nintensity = [1.0, 1.0, 1.0]\n[[lights]]\nkind = \"point\"\nposition = [0.5, 0.5, 0.0]\nintensity = [1.0, 1.0, 1.0]\n[[volumes]]\nfile = \"BOX\"\ndensity_scale = 2.0\nalbedo = [0.9, 0.9, 0.9]\n",
    );
}

/// Rays grazing the bounding box, exactly along voxel faces and through tile corners, and
/// axis-aligned rays (zero direction components) through the DDA.
#[test]
fn grazing_and_axis_aligned_rays() {
    // Looking straight down -Z along the box's face planes x = ±0.5 (cell boundary) and
    // y = 0: direction components exactly zero.
    for (name, pos) in [
        ("axis_centre", [0.0, 0.5, 3.0]),
        ("face_x", [0.5, 0.5, 3.0]),
        ("edge_xy", [0.5, 0.0, 3.0]),
        ("tile_corner", [0.125, 0.625, 3.0]),
    ] {
        let cam = format!(
            "[camera]\nposition = [{}, {}, {}]\nlook_at = [{}, {}, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 1.0\n",
            pos[0], pos[1], pos[2], pos[0], pos[1]
        );
        survive(
            name,
            &format!(
                "{cam}\n[integrator]\nmax_depth = 8\n[environment]\nradiance = [1.0, 1.0, 1.0]\n[[volumes]]\nfile = \"BOX\"\ndensity_scale = 2.0\nalbedo = [0.5, 0.5, 0.5]\n"
            ),
        );
    }
}

/// NaN, ±inf and negative voxels (bad/nan.vdb): no NaN in the image, counted in the stats.
#[test]
fn nonfinite_and_negative_voxels() {
    let text = format!(
        "{}\n[camera]\nposition = [0.2, 0.9, 2.5]\nlook_at = [0.2, 0.9, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n[integrator]\nmax_depth = 16\n[environment]\nradiance = [0.5, 0.5, 0.5]\n[[lights]]\nkind = \"directional\"\ndirection = [0.0, -1.0, 0.0]\nirradiance = [1.0, 1.0, 1.0]\n[[volumes]]\nfile = \"{}\"\ndensity_scale = 10.0\nalbedo = [0.9, 0.9, 0.9]\n",
        film(),
        brume_tests::shared("assets/bad/nan.vdb").display()
    );
    let built = build_toml("nan_grid", &text);
    let out = render(&built.scene, &VolPath::new(16), &built.settings, &|_| {});
    report("nan_grid", &out.stats);
    assert!(out.rgba.iter().all(|p| p.iter().all(|v| v.is_finite())));
    assert!(out.stats.nonfinite_voxels >= 3, "{:?}", out.stats);
    assert!(built.warnings.iter().any(|w| w.contains("non-finite")), "{:?}", built.warnings);
}

/// Albedo exactly 0 and 1, g = ±0.999, max_depth 1 and 10,000: the furnace with 10,000
/// bounces stays invisible and finishes (Russian roulette bounds it).
#[test]
fn extreme_optical_parameters() {
    for (albedo, g, depth) in [
        (0.0, 0.0, 64),
        (1.0, 0.999, 64),
        (1.0, -0.999, 64),
        (0.7, 0.5, 1),
        (1.0, 0.0, 10_000),
    ] {
        let (_, out) = survive(
            &format!("albedo{albedo}_g{g}_depth{depth}"),
            &format!(
                "{CAMERA}\n[integrator]\nmax_depth = {depth}\n[environment]\nradiance = [0.5, 0.5, 0.5]\n[[volumes]]\nfile = \"BOX\"\ndensity_scale = 4.0\nalbedo = [{albedo}, {albedo}, {albedo}]\nanisotropy = {g}\n"
            ),
        );
        if albedo == 1.0 && depth == 10_000 {
            let mean: f64 = out.rgba.iter().map(|p| f64::from(p[0])).sum::<f64>() / out.rgba.len() as f64;
            assert!((mean - 0.5).abs() < 0.03, "furnace mean {mean}");
        }
        if depth == 1 {
            // Only emission seen directly: the environment behind the box, attenuated.
            assert!(out.rgba.iter().all(|p| p[0] <= 0.5 + 1e-6));
        }
    }
}

/// Overlapping volumes with very different densities, and an empty grid.
#[test]
fn overlapping_and_empty_volumes() {
    survive(
        "overlap",
        &format!(
            "{CAMERA}\n[integrator]\nmax_depth = 32\n[environment]\nradiance = [0.5, 0.5, 0.5]\n[[lights]]\nkind = \"directional\"\ndirection = [0.0, -1.0, -0.5]\nirradiance = [2.0, 2.0, 2.0]\n[[volumes]]\nfile = \"BOX\"\ndensity_scale = 0.01\nalbedo = [0.9, 0.9, 0.9]\n[[volumes]]\nfile = \"CLOUD\"\ndensity_scale = 500.0\nalbedo = [0.8, 0.8, 0.8]\nanisotropy = -0.3\ntransform = {{ translate = [0.0, -0.6, 0.0], scale = 0.5 }}\n"
        ),
    );
    let text = format!(
        "{}{CAMERA}\n[environment]\nradiance = [0.5, 0.5, 0.5]\n[[volumes]]\nfile = \"{}\"\ndensity_scale = 1.0\nalbedo = [0.9, 0.9, 0.9]\n",
        film(),
        brume_tests::shared("assets/bad/empty.vdb").display()
    );
    let built = build_toml("empty_grid", &text);
    assert!(built.scene.media.is_empty());
    let out = render(&built.scene, &VolPath::new(64), &built.settings, &|_| {});
    assert!(out.rgba.iter().all(|p| p[0] == 0.5), "an empty grid shows the environment");
}

/// A floor coplanar with the box's bottom face (y = 0): no acne, no NaN, light reaches it.
#[test]
fn mesh_coplanar_with_a_volume_face() {
    let (_, out) = survive(
        "coplanar_floor",
        "[camera]\nposition = [0.0, 2.0, 2.5]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 50.0\n[integrator]\nmax_depth = 8\n[[lights]]\nkind = \"directional\"\ndirection = [0.0, -1.0, 0.0]\nirradiance = [2.0, 2.0, 2.0]\n[[volumes]]\nfile = \"BOX\"\ndensity_scale = 0.5\nalbedo = [0.5, 0.5, 0.5]\n[[meshes]]\nfile = \"FLOOR\"\n",
    );
    assert!(out.rgba.iter().any(|p| p[0] > 0.1));
}

/// A glTF written here: a 4 x 4 m quad at y = 0 (two triangles) plus a zero-area triangle
/// (three collinear vertices) and a triangle with a repeated vertex; `nan` puts a NaN in
/// one position.
fn degenerate_gltf(name: &str, nan: bool) -> std::path::PathBuf {
    let mut positions: Vec<[f32; 3]> = vec![
        [-2.0, 0.0, -2.0],
        [2.0, 0.0, -2.0],
        [2.0, 0.0, 2.0],
        [-2.0, 0.0, 2.0],
        [0.0, 0.5, 0.0],
        [0.5, 0.5, 0.0],
        [1.0, 0.5, 0.0],
    ];
    if nan {
        positions[5][1] = f32::NAN;
    }
    let indices: [u16; 12] = [0, 2, 1, 0, 3, 2, 4, 5, 6, 4, 4, 5];
    let mut bytes: Vec<u8> = positions.iter().flat_map(|p| p.iter().flat_map(|v| v.to_le_bytes())).collect();
    let pos_len = bytes.len();
    bytes.extend(indices.iter().flat_map(|i| i.to_le_bytes()));
    let b64 = brume_tests::base64(&bytes);
    let (min_y, max_y) = (0.0, 0.5);
    let json = format!(
        r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],"nodes":[{{"mesh":0}}],
"meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1,"material":0}}]}}],
"materials":[{{"pbrMetallicRoughness":{{"baseColorFactor":[0.5,0.5,0.5,1]}},"doubleSided":true}}],
"buffers":[{{"byteLength":{total},"uri":"data:application/octet-stream;base64,{b64}"}}],
"bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":{pos_len}}},{{"buffer":0,"byteOffset":{pos_len},"byteLength":24}}],
"accessors":[{{"bufferView":0,"componentType":5126,"count":7,"type":"VEC3","min":[-2,{min_y},-2],"max":[2,{max_y},2]}},
{{"bufferView":1,"componentType":5123,"count":12,"type":"SCALAR"}}]}}"#,
        total = bytes.len()
    );
    let path = brume_tests::scratch_dir("stress").join(format!("{name}.gltf"));
    std::fs::write(&path, json).expect("write gltf");
    path
}

/// Degenerate meshes: zero-area triangles render (they never hit), and NaN vertices are a
/// clear error naming the file and the mesh, never a panic or a NaN pixel.
#[test]
fn degenerate_meshes() {
    let ok = degenerate_gltf("degenerate", false);
    let (_, out) = survive(
        "degenerate_mesh",
        &format!(
            "[camera]\nposition = [0.0, 2.0, 2.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n[integrator]\nmax_depth = 4\n[[lights]]\nkind = \"directional\"\ndirection = [0.0, -1.0, 0.0]\nirradiance = [1.0, 1.0, 1.0]\n[[meshes]]\nfile = \"{}\"\n",
            ok.display()
        ),
    );
    let expect = 0.5 / std::f32::consts::PI;
    // Pixels on the quad show rho E / pi; those at its far edge are partly covered.
    assert!(
        out.rgba.iter().all(|p| p[0] <= expect * (1.0 + 1e-4)),
        "nothing brighter than the lit quad"
    );
    let on_quad = out.rgba.iter().filter(|p| (p[0] - expect).abs() < 1e-4 * expect).count();
    assert!(on_quad > out.rgba.len() / 2, "{on_quad} of {} pixels show the quad", out.rgba.len());
    let centre = out.rgba[out.rgba.len() / 2 + out.width as usize / 2][0];
    assert!((centre - expect).abs() < 1e-4 * expect, "centre {centre} vs {expect}");
    let bad = degenerate_gltf("nan_vertex", true);
    let text = format!("{}\n{CAMERA}\n[[meshes]]\nfile = \"{}\"\n", film(), bad.display());
    let path = brume_tests::scratch_dir("scenes").join("nan_vertex.toml");
    std::fs::write(&path, text).expect("write scene");
    let desc = brume_scene::load_scene(&path).expect("scene parses");
    let err = brume_scene::build::build_scene(&desc)
        .expect_err("NaN vertex must be rejected")
        .to_string();
    eprintln!("stress nan_vertex: {err}");
    assert!(err.contains("nan_vertex.gltf") && err.contains("meshes[0]"), "{err}");
}

/// Writes a minimal uncompressed OpenVDB file (version 224) holding one float grid with a
/// single active voxel of value `value` at index (0, 0, 0), voxel size `voxel` metres: the
/// layout OpenVDB writes (root → 32³ upper → 16³ lower → 8³ leaf).
fn one_voxel_vdb(path: &std::path::Path, value: f32, voxel: f64) {
    fn string(out: &mut Vec<u8>, s: &str) {
        out.extend((s.len() as u32).to_le_bytes());
        out.extend(s.as_bytes());
    }
    let mut f = Vec::new();
    f.extend(0x5644_4220_i64.to_le_bytes());
    f.extend(224u32.to_le_bytes());
    f.extend(10u32.to_le_bytes());
    f.extend(0u32.to_le_bytes());
    f.push(1); // has grid offsets
    f.extend(b"01234567-89ab-cdef-0123-456789abcdef");
    f.extend(0u32.to_le_bytes()); // no file metadata
    f.extend(1i32.to_le_bytes()); // one grid
    string(&mut f, "density");
    string(&mut f, "Tree_float_5_4_3");
    string(&mut f, "");
    let offsets_at = f.len();
    f.extend([0u8; 24]); // grid, block, end positions, patched below
    let grid_pos = f.len() as i64;
    f.extend(0u32.to_le_bytes()); // no compression
    f.extend(1u32.to_le_bytes()); // grid metadata: the class
    string(&mut f, "class");
    string(&mut f, "string");
    string(&mut f, "fog volume");
    string(&mut f, "UniformScaleMap");
    // scale, voxel size, inverse scale, inverse scale squared, inverse twice scale.
    for v in [voxel, voxel, 1.0 / voxel, 1.0 / (voxel * voxel), 0.5 / voxel] {
        for _ in 0..3 {
            f.extend(v.to_le_bytes());
        }
    }
    f.extend(1i32.to_le_bytes()); // buffer count
    f.extend(0.0f32.to_le_bytes()); // background
    f.extend(0u32.to_le_bytes()); // root tiles
    f.extend(1u32.to_le_bytes()); // root children
    f.extend([0u8; 12]); // child origin (0, 0, 0)
    for (mask_bytes, n_values) in [(4096usize, 32768usize), (512, 4096)] {
        let mut child_mask = vec![0u8; mask_bytes];
        child_mask[0] = 1;
        f.extend(child_mask);
        f.extend(vec![0u8; mask_bytes]); // value mask
        f.push(6); // all values stored
        f.extend(vec![0u8; 4 * n_values]);
    }
    let mut leaf_mask = [0u8; 64];
    leaf_mask[0] = 1;
    f.extend(leaf_mask); // leaf topology
    let block_pos = f.len() as i64;
    f.extend(leaf_mask); // leaf buffers: mask again, then the values
    f.push(6);
    f.extend(value.to_le_bytes());
    f.extend(vec![0u8; 4 * 511]);
    let end_pos = f.len() as i64;
    f[offsets_at..offsets_at + 8].copy_from_slice(&grid_pos.to_le_bytes());
    f[offsets_at + 8..offsets_at + 16].copy_from_slice(&block_pos.to_le_bytes());
    f[offsets_at + 16..offsets_at + 24].copy_from_slice(&end_pos.to_le_bytes());
    std::fs::write(path, f).expect("write vdb");
}

/// A one-voxel grid: it loads (one active voxel, the right bbox), its trilinear footprint
/// is a 2-voxel-wide tent, and a ray through its centre along an axis sees the exact
/// optical depth k · voxel (the tent integrates to one voxel length).
#[test]
fn one_voxel_grid() {
    let path = brume_tests::scratch_dir("stress").join("one_voxel.vdb");
    let voxel = 0.1;
    one_voxel_vdb(&path, 1.0, voxel);
    let grid = brume_vdb::VdbFile::open(&path)
        .and_then(|f| f.read_float_grid("density"))
        .unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(grid.active_voxel_count(), 1);
    assert_eq!(grid.active_index_bbox(), Some((glam::IVec3::ZERO, glam::IVec3::ZERO)));
    let k = 5.0;
    let (built, out) = survive(
        "one_voxel",
        &format!(
            "[camera]\nposition = [0.0, 0.0, 2.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 10.0\n[integrator]\nmax_depth = 16\n[environment]\nradiance = [1.0, 1.0, 1.0]\n[[volumes]]\nfile = \"{}\"\ndensity_scale = {k}\nalbedo = [0.0, 0.0, 0.0]\n",
            path.display()
        ),
    );
    let ray = brume_render::Ray {
        o: glam::DVec3::new(0.0, 0.0, 2.0),
        d: glam::DVec3::new(0.0, 0.0, -1.0),
    };
    let tau = k * density_integral(&built.scene.media[0], &ray, 0.0, f64::INFINITY);
    assert!((tau - k * voxel).abs() < 1e-6, "optical depth {tau} vs {}", k * voxel);
    assert!(out.rgba.iter().all(|p| p[0] <= 1.0 && p[0] >= 0.0));
}
