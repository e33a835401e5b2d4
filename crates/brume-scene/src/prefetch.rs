//! Decoding a scene's density grids while the rest of the scene file is still being read
//! (issue 17, instancing).
//!
//! A scene of 1,000 `[[volumes]]` of one VDB file spends ~3 ms reading its TOML on the
//! loading thread, while the grid decode that the build then waits for (~4 ms) uses the
//! rayon pool. So as soon as the TOML reader has read a `[[volumes]]` table
//! ([`crate::toml_tree::VolumeHint`]), the loader resolves its `file` as validation will,
//! and the first time it sees that file (by identity: device and inode, as the build tells
//! files apart) it queues a job on rayon's pool that opens the file and decodes the density
//! grid the volume will use (its `density_grid`, else the grid the build picks by default).
//! The job's result rides in the [`crate::SceneDesc`] to the build, which takes it instead
//! of opening and decoding the file itself.
//!
//! Nothing here changes what a scene loads to or which error it gives:
//! - the job only ever delivers a success; if opening the file, choosing the grid or
//!   decoding it fails (or panics), the job delivers nothing and the build does what it did
//!   before, giving its own error;
//! - the build uses what a job delivers only for the same resolved path, and a decoded grid
//!   only for the same grid index in the same file, so a hint that turns out wrong (a later
//!   `[volumes.shader]` table, a scene that fails validation) costs a decode, never a wrong
//!   grid;
//! - the build never waits for a job that has not started: it takes the job and runs it on
//!   its own thread (so a pool busy elsewhere, or of one thread, cannot stall it); a job that
//!   has started is waited for, and it needs no other thread to finish.
//!
//! A job whose scene description is dropped before the job starts does nothing; one that
//! has started runs to its end and its result is dropped.

use std::collections::{HashMap, HashSet};
use std::fmt;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError, Weak};

use brume_vdb::{FloatGrid, VdbFile};

use crate::build::{FileId, default_density_grid, file_id};

/// What a job delivers: the open file and its identity, and the density grid when it was
/// decoded (its index in the file and the grid).
pub(crate) struct Fetched {
    pub id: FileId,
    pub file: VdbFile,
    pub grid: Option<(usize, FloatGrid)>,
}

enum State {
    /// Queued on the pool, not started.
    Pending,
    /// Running on a pool thread.
    Running,
    /// Finished (`None`: something failed; the build does it again itself).
    Done(Option<Box<Fetched>>),
    /// Taken by the build (or by its thread, before it started).
    Taken,
}

struct Job {
    path: PathBuf,
    id: FileId,
    density_grid: Option<String>,
    state: Mutex<State>,
    finished: Condvar,
}

impl Job {
    fn state(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// Opens the file and decodes the grid; `None` on any failure (a panic included).
    fn fetch(&self) -> Option<Fetched> {
        catch_unwind(AssertUnwindSafe(|| {
            let file = VdbFile::open(&self.path).ok()?;
            let name = match &self.density_grid {
                Some(name) => name.clone(),
                None => default_density_grid(&file)?.to_owned(),
            };
            let grid = file
                .find_grid(&name)
                .ok()
                .and_then(|index| Some((index, file.read_float_grid_at(index).ok()?)));
            Some(Fetched {
                id: self.id.clone(),
                file,
                grid,
            })
        }))
        .ok()
        .flatten()
    }

    /// The pool's side: runs the job unless the build has taken it.
    fn run(&self) {
        {
            let mut state = self.state();
            if !matches!(*state, State::Pending) {
                return;
            }
            *state = State::Running;
        }
        let fetched = self.fetch();
        *self.state() = State::Done(fetched.map(Box::new));
        self.finished.notify_all();
    }

    /// The build's side: the result, running the job here if it has not started, waiting
    /// for it if it has; `None` if it failed or was taken before.
    fn take(&self) -> Option<Fetched> {
        let mut state = self.state();
        loop {
            match std::mem::replace(&mut *state, State::Taken) {
                State::Pending => {
                    drop(state);
                    return self.fetch();
                }
                State::Running => {
                    *state = State::Running;
                    state = self.finished.wait(state).unwrap_or_else(PoisonError::into_inner);
                }
                State::Done(fetched) => return fetched.map(|fetched| *fetched),
                State::Taken => return None,
            }
        }
    }
}

/// The jobs started for a scene, one per distinct file (see the module docs). Clones share
/// the jobs: the first build to ask for a file takes its result, later builds open and
/// decode it themselves. Equal to every other (it does not change what the scene is).
#[derive(Clone, Default)]
pub(crate) struct Prefetch {
    jobs: Vec<Arc<Job>>,
    /// `file` as written (before resolving) of every hint seen, to skip repeats cheaply.
    written: HashSet<String>,
    /// The last of `written` (the empty string before the first).
    last: String,
    /// Resolved path to its job; the identities of the jobs' files.
    paths: HashMap<PathBuf, usize>,
    ids: HashSet<FileId>,
}

impl Prefetch {
    /// For the volume `file` (as written, `base` its scene's folder) with `density_grid`:
    /// [`Self::start`] the first time the loader sees `file`, nothing after (a scene of
    /// 1,000 instances names one file 1,000 times).
    pub(crate) fn hint(&mut self, base: &Path, file: &str, density_grid: Option<&str>) {
        // The last one first: instances of one file usually follow each other.
        if self.last == file || self.written.contains(file) {
            return;
        }
        self.written.insert(file.to_owned());
        file.clone_into(&mut self.last);
        self.start(base.join(file), density_grid);
    }

    /// Starts decoding `path`'s density grid (`density_grid`, else the default one) on the
    /// pool, unless `path` is not a file whose identity can be read or a job already has
    /// that file. `path` is resolved as validation resolves a volume's `file`.
    pub(crate) fn start(&mut self, path: PathBuf, density_grid: Option<&str>) {
        if self.paths.contains_key(&path) {
            return;
        }
        let Ok(id) = file_id(&path) else { return };
        if !self.ids.insert(id.clone()) {
            return;
        }
        self.paths.insert(path.clone(), self.jobs.len());
        let job = Arc::new(Job {
            path,
            id,
            density_grid: density_grid.map(str::to_owned),
            state: Mutex::new(State::Pending),
            finished: Condvar::new(),
        });
        let weak: Weak<Job> = Arc::downgrade(&job);
        rayon::spawn(move || {
            if let Some(job) = weak.upgrade() {
                job.run();
            }
        });
        self.jobs.push(job);
    }

    /// The result of the job for `path` (see [`Job::take`]), `None` if there is none.
    pub(crate) fn take(&self, path: &Path) -> Option<Fetched> {
        self.jobs.get(*self.paths.get(path)?)?.take()
    }

    /// Number of jobs started.
    #[cfg(test)]
    pub(crate) fn len(&self) -> usize {
        self.jobs.len()
    }
}

impl PartialEq for Prefetch {
    fn eq(&self, _other: &Self) -> bool {
        true
    }
}

impl fmt::Debug for Prefetch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Prefetch")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::build::{BuiltScene, build_scene};
    use crate::{SceneDesc, SceneFormat, parse_scene_str};

    fn asset(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/assets").join(name)
    }

    /// A fresh folder under the system's temp dir.
    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("brume-prefetch-{}-{name}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        dir
    }

    /// A scene of one volume per entry of `volumes` (`file`, extra lines), in `dir`.
    fn scene(dir: &Path, volumes: &[(&str, &str)]) -> SceneDesc {
        let mut text = String::from(
            "[film]\nwidth = 8\nheight = 6\nspp = 1\n[camera]\nposition = [0, 0.5, 6]\nlook_at = [0, 0.5, 0]\nup = [0, 1, 0]\nfov_y = 40\n",
        );
        for (i, (file, extra)) in volumes.iter().enumerate() {
            text += &format!(
                "[[volumes]]\nfile = {file:?}\ndensity_scale = 4.0\nalbedo = [0.8, 0.8, 0.8]\ntransform = {{ translate = [{}, 0, 0], scale = 0.5 }}\n{extra}\n",
                i as f64 * 0.25 - 0.5
            );
        }
        parse_scene_str(&text, SceneFormat::Toml, &dir.join("scene.toml")).unwrap_or_else(|e| panic!("{e}\n{text}"))
    }

    /// `desc` without its jobs: the build opens and decodes every file itself, as before.
    fn without_jobs(desc: &SceneDesc) -> SceneDesc {
        SceneDesc {
            prefetch: Prefetch::default(),
            ..desc.clone()
        }
    }

    /// The image of a built scene (volpath, one sample per pixel), as bits.
    fn image(built: &BuiltScene) -> Vec<u32> {
        let integrator = brume_render::VolPath::new(built.integrator.max_depth);
        let out = brume_render::render(&built.scene, &integrator, &built.settings, &|_| {});
        out.rgba.iter().flatten().map(|v| v.to_bits()).collect()
    }

    fn build(desc: &SceneDesc) -> Result<BuiltScene, String> {
        build_scene(desc).map_err(|e| format!("{e:?}"))
    }

    #[test]
    fn one_job_per_file_and_the_same_scene_as_without_it() {
        let dir = scratch("same");
        let cloud = asset("cloud.vdb");
        let cloud = cloud.to_str().expect("a UTF-8 path");
        // The same file twice more, once spelled differently: one job, one decode.
        let other = format!("{}/../assets/cloud.vdb", asset("").display());
        let desc = scene(&dir, &[(cloud, ""), (cloud, ""), (&other, "")]);
        assert_eq!(desc.prefetch.len(), 1);
        let ahead = build(&desc).expect("a scene");
        let before = build(&without_jobs(&desc)).expect("a scene");
        assert_eq!(ahead.grids, before.grids);
        assert_eq!((ahead.grids.files_opened, ahead.grids.grids_decoded), (1, 1));
        assert_eq!(ahead.warnings, before.warnings);
        assert_eq!(ahead.inputs, before.inputs);
        assert_eq!(ahead.scene.media.len(), 3);
        assert_eq!(image(&ahead), image(&before), "the grid decoded ahead renders the same bits");
        // The job is taken by the first build: a clone's build decodes the file itself.
        let again = build(&desc.clone()).expect("a scene");
        assert_eq!(again.grids, before.grids);
        assert_eq!(image(&again), image(&before));
        // Two files (and a grid named in the file): two jobs.
        let desc = scene(
            &dir,
            &[
                (cloud, "density_grid = \"density\""),
                (asset("box.vdb").to_str().expect("UTF-8"), ""),
            ],
        );
        assert_eq!(desc.prefetch.len(), 2);
        let ahead = build(&desc).expect("a scene");
        let before = build(&without_jobs(&desc)).expect("a scene");
        assert_eq!((ahead.grids, ahead.grids.grids_decoded), (before.grids, 2));
        assert_eq!(image(&ahead), image(&before));
    }

    #[test]
    fn errors_are_the_same_as_without_the_job() {
        let dir = scratch("errors");
        let bytes = std::fs::read(asset("cloud.vdb")).expect("cloud.vdb");
        for (name, length) in [("header.vdb", 100), ("tree.vdb", 4000), ("buffers.vdb", bytes.len() / 2)] {
            std::fs::write(dir.join(name), &bytes[..length]).expect("a truncated copy");
        }
        std::fs::write(dir.join("text.vdb"), "not a VDB file").expect("a file");
        let cloud = asset("cloud.vdb");
        let cloud = cloud.to_str().expect("a UTF-8 path");
        let level_set = asset("sphere_ls.vdb");
        let cases: Vec<(&str, &str)> = vec![
            ("header.vdb", ""),
            ("tree.vdb", ""),
            ("buffers.vdb", ""),
            ("text.vdb", ""),
            (cloud, "density_grid = \"nope\""),
            (level_set.to_str().expect("a UTF-8 path"), ""),
        ];
        for (file, extra) in cases {
            let desc = scene(&dir, &[(file, extra)]);
            assert_eq!(desc.prefetch.len(), 1, "{file}");
            let ahead = build(&desc).expect_err("a build error");
            let before = build(&without_jobs(&desc)).expect_err("a build error");
            assert_eq!(ahead, before, "{file} {extra}");
        }
        // A shader's grid, an emission grid: the job decodes the default grid, the build
        // the one asked for.
        let desc = scene(&dir, &[(cloud, "emission_grid = \"density\"\nemission_scale = 0.5")]);
        assert_eq!(build(&desc).map(|b| b.grids), build(&without_jobs(&desc)).map(|b| b.grids));
    }

    /// A job of `path`, not queued on the pool.
    fn job(path: &Path, density_grid: Option<&str>) -> Job {
        Job {
            path: path.to_path_buf(),
            id: file_id(path).expect("a file"),
            density_grid: density_grid.map(str::to_owned),
            state: Mutex::new(State::Pending),
            finished: Condvar::new(),
        }
    }

    #[test]
    fn a_job_not_started_is_run_by_the_build_and_only_once() {
        let cloud = asset("cloud.vdb");
        let pending = job(&cloud, None);
        let fetched = pending.take().expect("run on this thread");
        assert!(fetched.grid.is_some_and(|(index, _)| fetched.file.grids()[index].name == "density"));
        // The pool's turn comes after: nothing to do, and nothing left to take.
        pending.run();
        assert!(matches!(*pending.state(), State::Taken));
        assert!(pending.take().is_none());
        // Run by the pool first: taken once.
        let ran = job(&cloud, Some("density"));
        ran.run();
        assert!(matches!(*ran.state(), State::Done(Some(_))));
        assert!(ran.take().is_some_and(|f| f.grid.is_some()));
        assert!(ran.take().is_none());
        // A grid that is not there: the file without a grid; a file that is not a VDB: nothing.
        assert!(job(&cloud, Some("nope")).take().is_some_and(|f| f.grid.is_none()));
        let text = Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml");
        assert!(job(&text, None).take().is_none());
    }

    #[test]
    fn paths_that_cannot_be_jobs_start_none() {
        let mut prefetch = Prefetch::default();
        prefetch.start(asset("missing.vdb"), None);
        prefetch.start(asset(""), None); // a folder: its identity is read, its open fails
        prefetch.start(asset("cloud.vdb"), None);
        prefetch.start(asset("cloud.vdb"), Some("density"));
        assert_eq!(prefetch.len(), 2);
        assert!(prefetch.take(&asset("")).is_none());
        assert!(prefetch.take(&asset("missing.vdb")).is_none());
        assert!(prefetch.take(&asset("cloud.vdb")).is_some_and(|f| f.grid.is_some()));
        assert!(prefetch.take(&asset("cloud.vdb")).is_none());
        // Hints: `file` as written, resolved against the scene's folder, each once.
        let mut prefetch = Prefetch::default();
        let base = asset("");
        for _ in 0..3 {
            prefetch.hint(&base, "box.vdb", None);
            prefetch.hint(&base, "../assets/box.vdb", None); // the same file: no second job
        }
        assert_eq!((prefetch.len(), prefetch.written.len()), (1, 2));
        assert!(prefetch.take(&base.join("../assets/box.vdb")).is_none());
        assert!(prefetch.take(&base.join("box.vdb")).is_some_and(|f| f.grid.is_some()));
    }

    /// A FIFO and a character device as a volume's file: the job opens nothing that can
    /// block (brume_vdb refuses them from their metadata) and delivers nothing, so the
    /// build gives validation's error. Taken on another thread with a deadline, so that a
    /// job that did block fails the test instead of hanging it.
    #[cfg(unix)]
    #[test]
    fn fifos_and_devices_deliver_nothing_and_never_block() {
        let dir = scratch("fifo");
        let fifo = dir.join("grid.vdb");
        let _ = std::fs::remove_file(&fifo);
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        assert!(made.is_ok_and(|s| s.success()), "mkfifo {}", fifo.display());
        for path in [fifo.clone(), PathBuf::from("/dev/zero"), PathBuf::from("/dev/null")] {
            let mut prefetch = Prefetch::default();
            prefetch.start(path.clone(), None);
            let (send, receive) = std::sync::mpsc::channel();
            let taken = path.clone();
            std::thread::spawn(move || {
                let _ = send.send(prefetch.take(&taken).is_none());
            });
            let nothing = receive.recv_timeout(std::time::Duration::from_secs(20));
            assert_eq!(nothing, Ok(true), "{}", path.display());
        }
        // Loading the scene refuses the FIFO by name, with the jobs or without.
        let text = format!(
            "[film]\nwidth = 8\nheight = 6\nspp = 1\n[camera]\nposition = [0, 0.5, 6]\nlook_at = [0, 0.5, 0]\nup = [0, 1, 0]\nfov_y = 40\n[[volumes]]\nfile = {:?}\ndensity_scale = 1.0\nalbedo = [0.5, 0.5, 0.5]\n",
            fifo.to_str().expect("a UTF-8 path")
        );
        let error = parse_scene_str(&text, SceneFormat::Toml, &dir.join("scene.toml")).expect_err("a FIFO is refused");
        assert!(format!("{error}").contains("a FIFO"), "{error}");
        let _ = std::fs::remove_file(&fifo);
    }

    /// A scene naming 10^5 volumes: one job for one file however it is repeated, none for
    /// 10^5 files that do not exist, and every hint after the first of a name is a lookup.
    #[test]
    fn a_hundred_thousand_hints_start_one_job() {
        let base = asset("");
        let mut prefetch = Prefetch::default();
        for k in 0..100_000 {
            prefetch.hint(&base, if k % 2 == 0 { "cloud.vdb" } else { "../assets/cloud.vdb" }, None);
        }
        assert_eq!((prefetch.len(), prefetch.written.len()), (1, 2));
        let mut missing = Prefetch::default();
        for k in 0..100_000 {
            missing.hint(&base, &format!("missing-{k}.vdb"), None);
        }
        assert_eq!(missing.len(), 0);
        assert!(prefetch.take(&base.join("cloud.vdb")).is_some_and(|f| f.grid.is_some()));
    }
}
