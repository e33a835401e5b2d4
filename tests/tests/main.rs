//! The integration, analytic, statistical and golden tests of the Brume workspace, as one
//! test binary: one module per concern (run one with `cargo test -p brume-tests --test
//! integration golden::`). One binary links once, instead of once per file, which keeps the
//! default tier's build inside its budget; tests in different modules run concurrently in
//! one process, so each writes its files under a scratch folder named after its own module
//! (`brume_tests::scratch_dir`).

mod aovs;
mod bvh_degenerate;
mod bvh_triangles;
mod bvh_volumes;
mod camera_transform;
mod chromatic;
mod emission_nee;
mod exr_fuzz;
mod exr_refs;
mod exr_roundtrip;
mod gltf_fuzz;
mod gltf_load;
mod golden;
mod index_range;
mod instancing;
mod light_tree;
mod lights_v2;
mod majorant;
mod motion_blur;
mod opaque;
mod phase;
mod principled;
mod raymarch_convergence;
mod render_analytic;
mod render_controls;
mod render_determinism;
mod render_reference;
mod render_stats;
mod scene_fuzz;
mod scene_load;
mod scene_reject;
mod stress;
mod surfaces_analytic;
mod v2_controls_reject;
mod vdb_bad;
mod vdb_box;
mod vdb_dense;
mod vdb_fuzz;
mod vdb_oracle;
mod vdb_stream;
mod vdb_truth;
mod vdb_write;
