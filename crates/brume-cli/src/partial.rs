//! Partial files (`.bpart`): the exact per-pixel sums of a region of a frame over a sample
//! range, with their provenance. `--samples A..B` and `--region` write them, `--checkpoint`
//! saves one (possibly unfinished: each pixel has its own count), `brume merge` adds them
//! and `--resume` continues one. Layout (version 2, little-endian):
//!
//! ```text
//! magic "BRUMEPRT" | u32 version | u32 header length H | H bytes of JSON header
//! | u64 payload length P (uncompressed) | u64 stored length S | S bytes: LZ4 block of the payload
//! | u32 CRC-32 of every byte before it
//! ```
//!
//! The payload holds, per pixel of the region in row-major order, the number of samples
//! taken (u32) and the 27 words (u64) of its sums ([`PixelSums::words`]), then the words of
//! its AOV sums for the header's `aovs` ([`AovAccum::push_words`]; none without). Every size is
//! checked against the header's region before anything is allocated, and the checksum
//! before anything is decoded.

use std::io::Read as _;
use std::path::Path;
use std::sync::OnceLock;

use anyhow::{Context, Result, bail};
use brume_render::accum::PixelSums;
use brume_render::aov::AovAccum;
use brume_render::sum_film::{Region, SumFilm};
use brume_render::{Aov, AovSet};
use serde::{Deserialize, Serialize};

/// The first bytes of every partial file.
pub const MAGIC: &[u8; 8] = b"BRUMEPRT";
/// The layout this build reads and writes.
pub const VERSION: u32 = 2;
/// Largest JSON header read.
const MAX_HEADER: usize = 1 << 20;
/// Bytes of a pixel in the payload, AOVs of `set` included.
fn pixel_bytes(set: AovSet) -> usize {
    4 + 8 * (PixelSums::WORDS + AovAccum::word_count(set))
}
/// Fixed bytes around the header and payload.
const FRAME_BYTES: usize = 8 + 4 + 4 + 8 + 8 + 4;

/// What a partial file says about itself.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    /// Brume's version.
    pub brume_version: String,
    /// The build that wrote it ([`build_id`]).
    pub build_id: String,
    /// The scene file (absolute when written by `brume render`).
    pub scene: String,
    /// Fingerprint of the scene file and every asset it read ([`scene_hash`]).
    pub scene_hash: String,
    /// Seed of the random streams.
    pub seed: u64,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Samples per pixel of the whole render.
    pub spp: u32,
    /// Integrator, max depth and ray-march step, as rendered.
    pub integrator: String,
    /// Path depth.
    pub max_depth: u32,
    /// Ray-march step in voxels.
    pub step: f64,
    /// The sample range `[A, B)` this file is for.
    pub samples: [u32; 2],
    /// The pixel rectangle `[x0, y0, x1, y1]` this file is for.
    pub region: [u32; 4],
    /// Seconds of rendering so far (all runs of a resumed checkpoint).
    pub render_seconds: f64,
    /// The AOVs whose sums the file holds (`film.aovs`, in the contract's order).
    #[serde(default)]
    pub aovs: Vec<String>,
    /// For a checkpoint: how to finish the render.
    #[serde(default)]
    pub resume: Option<ResumeInfo>,
}

/// What `--resume` needs besides the sums.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ResumeInfo {
    /// The final output (EXR, or the partial file for a split render).
    pub output: String,
    /// The PNG preview, if any.
    pub preview: Option<String>,
    /// Preview exposure.
    pub exposure: f32,
    /// Whether variance channels are written.
    pub variance: bool,
    /// Seconds between checkpoints.
    pub checkpoint_every: f64,
}

impl Header {
    /// The region as a [`Region`].
    pub fn region(&self) -> Region {
        let [x0, y0, x1, y1] = self.region;
        Region { x0, y0, x1, y1 }
    }

    /// The region and samples in words, for messages.
    pub fn describe(&self) -> String {
        let [x0, y0, x1, y1] = self.region;
        format!("samples {}..{} of pixels {x0},{y0}..{x1},{y1}", self.samples[0], self.samples[1])
    }

    /// The AOV set of [`Header::aovs`]; an unknown name is an error naming the file.
    pub fn aov_set(&self, path: &Path) -> Result<AovSet> {
        let mut set = AovSet::NONE;
        for name in &self.aovs {
            let Some(aov) = Aov::from_name(name) else {
                bail!("{}: corrupted: unknown AOV {name:?} in the header", path.display());
            };
            set.insert(aov);
        }
        Ok(set)
    }

    /// The names of `set`, for [`Header::aovs`].
    pub fn aov_names(set: AovSet) -> Vec<String> {
        set.iter().map(|a| a.name().to_owned()).collect()
    }

    fn check(&self, path: &Path) -> Result<()> {
        let [x0, y0, x1, y1] = self.region;
        let [a, b] = self.samples;
        let name = path.display();
        if !(x0 < x1 && y0 < y1 && x1 <= self.width && y1 <= self.height) {
            bail!(
                "{name}: region {x0},{y0},{x1},{y1} is empty or outside the {} x {} image",
                self.width,
                self.height
            );
        }
        if !(a < b && b <= self.spp) {
            bail!("{name}: sample range {a}..{b} is empty or beyond the render's {} spp", self.spp);
        }
        if Self::aov_names(self.aov_set(path)?) != self.aovs {
            bail!("{name}: corrupted: the AOV list {:?} repeats a name or is out of order", self.aovs);
        }
        Ok(())
    }
}

/// A partial file read and checked: its header and sums.
#[derive(Debug)]
pub struct Partial {
    /// The header.
    pub header: Header,
    /// The sums (region and first sample as in the header).
    pub film: SumFilm,
}

impl Partial {
    /// The first pixel (x, y) short of its samples and its count, if any.
    pub fn first_unfinished(&self) -> Option<(u32, u32, u32)> {
        let n = self.header.samples[1] - self.header.samples[0];
        let r = self.film.region;
        let w = r.width().max(1) as usize;
        self.film
            .pixels
            .iter()
            .position(|p| p.count != n)
            .map(|i| (r.x0 + (i % w) as u32, r.y0 + (i / w) as u32, self.film.pixels[i].count))
    }
}

/// Encodes a partial file.
pub fn encode(header: &Header, film: &SumFilm) -> Result<Vec<u8>> {
    let json = serde_json::to_vec(header).context("encoding the partial file's header")?;
    let set = film.aov_set;
    if Header::aov_names(set) != header.aovs {
        bail!(
            "internal error: the partial file's header names AOVs {:?}, its film has {:?}",
            header.aovs,
            Header::aov_names(set)
        );
    }
    let mut raw = Vec::with_capacity(film.pixels.len() * pixel_bytes(set));
    let mut aov_words = Vec::with_capacity(AovAccum::word_count(set));
    let no_aovs = AovAccum::default();
    for (k, p) in film.pixels.iter().enumerate() {
        raw.extend_from_slice(&p.count.to_le_bytes());
        aov_words.clear();
        film.aovs.get(k).unwrap_or(&no_aovs).push_words(set, &mut aov_words);
        for w in p.words().into_iter().chain(aov_words.iter().copied()) {
            raw.extend_from_slice(&w.to_le_bytes());
        }
    }
    let stored = lz4_flex::block::compress(&raw);
    let mut out = Vec::with_capacity(FRAME_BYTES + json.len() + stored.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&u32::try_from(json.len()).unwrap_or(u32::MAX).to_le_bytes());
    out.extend_from_slice(&json);
    out.extend_from_slice(&(raw.len() as u64).to_le_bytes());
    out.extend_from_slice(&(stored.len() as u64).to_le_bytes());
    out.extend_from_slice(&stored);
    let crc = crc32fast::hash(&out);
    out.extend_from_slice(&crc.to_le_bytes());
    Ok(out)
}

/// Reads `path`'s header only (checked like [`read`], without decoding the sums).
pub fn read_header(path: &Path) -> Result<Header> {
    let bytes = read_bytes(path, None)?;
    Ok(parse(path, &bytes, None)?.0)
}

/// Reads and checks a partial file; `max_bytes` bounds the decoded sums.
pub fn read(path: &Path, max_bytes: Option<u64>) -> Result<Partial> {
    let bytes = read_bytes(path, max_bytes)?;
    let (header, payload, raw_len) = parse(path, &bytes, max_bytes)?;
    let name = path.display();
    let mut raw = vec![0u8; raw_len];
    match lz4_flex::block::decompress_into(payload, &mut raw) {
        Ok(n) if n == raw_len => {}
        Ok(n) => bail!("{name}: corrupted: the sums decode to {n} bytes, {raw_len} expected"),
        Err(e) => bail!("{name}: corrupted: cannot decode the sums: {e}"),
    }
    let region = header.region();
    let range = header.samples[1] - header.samples[0];
    let set = header.aov_set(path)?;
    let mut film = SumFilm {
        region,
        first: header.samples[0],
        pixels: Vec::with_capacity(region.pixel_count()),
        aov_set: set,
        aovs: Vec::with_capacity(if set.needs_samples() { region.pixel_count() } else { 0 }),
    };
    let mut words = [0u64; PixelSums::WORDS];
    let mut aov_words = vec![0u64; AovAccum::word_count(set)];
    for chunk in raw.chunks_exact(pixel_bytes(set)) {
        let (count, rest) = chunk.split_at(4);
        let count = u32::from_le_bytes(count.try_into().unwrap_or_default());
        let mut le = rest.chunks_exact(8).map(|b| u64::from_le_bytes(b.try_into().unwrap_or_default()));
        for (w, v) in words.iter_mut().zip(&mut le) {
            *w = v;
        }
        for (w, v) in aov_words.iter_mut().zip(&mut le) {
            *w = v;
        }
        let i = film.pixels.len() as u32;
        let (x, y) = (region.x0 + i % region.width(), region.y0 + i / region.width());
        if count > range {
            bail!(
                "{name}: corrupted: pixel ({x}, {y}) has {count} samples, more than its range {}..{}",
                header.samples[0],
                header.samples[1]
            );
        }
        film.pixels.push(PixelSums::from_words(&words, count));
        if set.needs_samples() {
            match AovAccum::from_words(set, &aov_words) {
                Some(a) => film.aovs.push(a),
                None => bail!("{name}: corrupted: the AOV sums of pixel ({x}, {y}) are not valid"),
            }
        }
    }
    Ok(Partial { header, film })
}

fn read_bytes(path: &Path, max_bytes: Option<u64>) -> Result<Vec<u8>> {
    let name = path.display();
    let file = std::fs::File::open(path).with_context(|| format!("{name}: cannot open the partial file"))?;
    let meta = file.metadata().with_context(|| format!("{name}: cannot read the partial file"))?;
    if !meta.is_file() {
        bail!("{name}: not a regular file");
    }
    let len = meta.len();
    if let Some(max) = max_bytes {
        if len > max {
            bail!("{name}: the file has {len} bytes, more than the memory limit of {max}");
        }
    }
    let mut bytes = Vec::with_capacity(usize::try_from(len).unwrap_or(0));
    file.take(len)
        .read_to_end(&mut bytes)
        .with_context(|| format!("{name}: cannot read the partial file"))?;
    Ok(bytes)
}

/// Checks the frame, checksum and header; returns the header, the stored sums and their
/// decoded length.
fn parse<'a>(path: &Path, bytes: &'a [u8], max_bytes: Option<u64>) -> Result<(Header, &'a [u8], usize)> {
    let name = path.display();
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        bail!("{name}: not a Brume partial file (it does not start with {:?})", "BRUMEPRT");
    }
    let u32_at = |at: usize| bytes.get(at..at + 4).and_then(|b| b.try_into().ok()).map(u32::from_le_bytes);
    let u64_at = |at: usize| bytes.get(at..at + 8).and_then(|b| b.try_into().ok()).map(u64::from_le_bytes);
    let truncated = || anyhow::anyhow!("{name}: truncated ({} bytes): not a whole partial file", bytes.len());
    let version = u32_at(8).ok_or_else(truncated)?;
    if version != VERSION {
        bail!("{name}: partial file version {version}; this build reads version {VERSION}");
    }
    let header_len = u32_at(12).ok_or_else(truncated)? as usize;
    if header_len > MAX_HEADER {
        bail!("{name}: corrupted: a header of {header_len} bytes (at most {MAX_HEADER})");
    }
    let raw_at = 16 + header_len;
    let raw_len = u64_at(raw_at).ok_or_else(truncated)?;
    let stored_len = u64_at(raw_at + 8).ok_or_else(truncated)?;
    let stored_at = raw_at + 16;
    let expected_len = (stored_at as u64).checked_add(stored_len).and_then(|n| n.checked_add(4));
    if expected_len != Some(bytes.len() as u64) {
        if expected_len.is_some_and(|n| n > bytes.len() as u64) {
            return Err(truncated());
        }
        bail!(
            "{name}: corrupted: {} bytes, the frame says {}",
            bytes.len(),
            expected_len.map_or("more".to_owned(), |n| n.to_string())
        );
    }
    let crc_at = bytes.len() - 4;
    let crc = u32_at(crc_at).ok_or_else(truncated)?;
    if crc32fast::hash(&bytes[..crc_at]) != crc {
        bail!("{name}: corrupted: the checksum does not match (the file was changed or damaged)");
    }
    let header: Header =
        serde_json::from_slice(&bytes[16..raw_at]).with_context(|| format!("{name}: the partial file's header is not valid"))?;
    header.check(path)?;
    let pixels = header.region().pixel_count() as u64;
    let per_pixel = pixel_bytes(header.aov_set(path)?);
    let expected_raw = pixels.checked_mul(per_pixel as u64);
    if expected_raw != Some(raw_len) {
        bail!("{name}: corrupted: {raw_len} bytes of sums for {pixels} pixels ({per_pixel} a pixel expected)");
    }
    if let Some(max) = max_bytes {
        if raw_len > max {
            bail!("{name}: the sums of {pixels} pixels take {raw_len} bytes, more than the memory limit of {max}");
        }
    }
    let raw_len = usize::try_from(raw_len).map_err(|_| anyhow::anyhow!("{name}: too large for this machine"))?;
    Ok((header, &bytes[stored_at..crc_at], raw_len))
}

/// Identifies this build: its version and the CRC-32 of its executable (two builds from
/// different sources never merge each other's partials, whose sums they may not agree on).
pub fn build_id() -> String {
    static ID: OnceLock<String> = OnceLock::new();
    ID.get_or_init(|| {
        let exe = std::env::current_exe().and_then(std::fs::read);
        match exe {
            Ok(bytes) => format!("{}-{:08x}", env!("CARGO_PKG_VERSION"), crc32fast::hash(&bytes)),
            Err(_) => format!("{}-unknown", env!("CARGO_PKG_VERSION")),
        }
    })
    .clone()
}

/// Fingerprint of a scene: CRC-32 and total length of the contents of every file it read
/// (the scene file first), so a copy on another machine has the same one.
pub fn scene_hash(inputs: &[std::path::PathBuf]) -> Result<String> {
    let mut crc = crc32fast::Hasher::new();
    let mut total = 0u64;
    let mut buf = vec![0u8; 1 << 20];
    for path in inputs {
        let mut file = std::fs::File::open(path).with_context(|| format!("{}: cannot read it to fingerprint the scene", path.display()))?;
        let mut len = 0u64;
        loop {
            let n = file
                .read(&mut buf)
                .with_context(|| format!("{}: cannot read it to fingerprint the scene", path.display()))?;
            if n == 0 {
                break;
            }
            crc.update(&buf[..n]);
            len += n as u64;
        }
        crc.update(&len.to_le_bytes());
        total += len;
    }
    Ok(format!("{:08x}-{total}", crc.finalize()))
}
