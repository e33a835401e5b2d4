//! Large arrays on transparent huge pages (Linux), without `unsafe`.
//!
//! On a 1M-triangle mesh the queries wait on memory: every node and triangle visited is a
//! cache miss, and with 4 KiB pages also a TLB miss (48 MB of nodes and triangles is 12,000
//! pages, against a second-level TLB of 1,500 to 2,000 entries on current cores), so a
//! page walk comes on top of most misses. Embree asks for huge pages for its BVH (its
//! `os_malloc` advises `MADV_HUGEPAGE` on large allocations; 100 MB of `AnonHugePages`
//! while `embree_bvh.py` runs); the bench machine's kernel gives them only on request
//! (`enabled` is `madvise`). A [`HugeBuf`] is an anonymous mapping advised
//! `MADV_HUGEPAGE` (through memmap2's safe `advise`), its slice starting on a 2 MiB
//! boundary, viewed as `[T]` by bytemuck. Its pages come from the kernel zeroed 2 MiB at
//! a time (one page fault where 4 KiB pages took 512), but when no huge page is free the
//! fault waits for the kernel's compaction: the first 56 MB in a fresh process took
//! 10–370 ms (`benches/README.md`, session 8).
//!
//! Small arrays, other systems and a failed mapping use a `Vec` instead: the contents and
//! every answer are the same either way, only the speed differs.

use bytemuck::Pod;

/// The huge page size (x86-64, aarch64 with 4 KiB base pages).
#[cfg(target_os = "linux")]
const HUGE_PAGE: usize = 1 << 21;

/// A fixed-length, zero-initialised array of `T`, on huge pages where that pays.
pub(crate) struct HugeBuf<T> {
    storage: Storage<T>,
}

enum Storage<T> {
    Vec(Vec<T>),
    #[cfg(target_os = "linux")]
    Map {
        map: memmap2::MmapMut,
        /// Byte offset of the array in `map` (to the first 2 MiB boundary).
        offset: usize,
        len: usize,
    },
}

impl<T: Pod> HugeBuf<T> {
    /// `len` zeroed elements (`T::zeroed()`), mapped on huge pages from 2 MiB on.
    pub(crate) fn zeroed(len: usize) -> Self {
        #[cfg(target_os = "linux")]
        if let Some(buf) = Self::mapped(len) {
            return buf;
        }
        Self {
            storage: Storage::Vec(vec![T::zeroed(); len]),
        }
    }

    #[cfg(target_os = "linux")]
    fn mapped(len: usize) -> Option<Self> {
        let bytes = len.checked_mul(std::mem::size_of::<T>())?;
        if bytes < HUGE_PAGE || std::mem::align_of::<T>() > 4096 {
            return None;
        }
        let map = memmap2::MmapMut::map_anon(bytes.checked_add(HUGE_PAGE)?).ok()?;
        // A refused advice (a kernel without THP) leaves 4 KiB pages: still correct.
        let _ = map.advise(memmap2::Advice::HugePage);
        let address = map.as_ptr() as usize;
        let offset = address.next_multiple_of(HUGE_PAGE) - address;
        Some(Self {
            storage: Storage::Map { map, offset, len },
        })
    }

    /// A copy of `data` (on huge pages if large).
    pub(crate) fn from_slice(data: &[T]) -> Self {
        let mut buf = Self::zeroed(data.len());
        buf.as_mut_slice().copy_from_slice(data);
        buf
    }

    #[inline(always)]
    pub(crate) fn as_slice(&self) -> &[T] {
        match &self.storage {
            Storage::Vec(v) => v,
            #[cfg(target_os = "linux")]
            Storage::Map { map, offset, len } => bytemuck::cast_slice(&map[*offset..*offset + *len * std::mem::size_of::<T>()]),
        }
    }

    #[inline(always)]
    pub(crate) fn as_mut_slice(&mut self) -> &mut [T] {
        match &mut self.storage {
            Storage::Vec(v) => v,
            #[cfg(target_os = "linux")]
            Storage::Map { map, offset, len } => bytemuck::cast_slice_mut(&mut map[*offset..*offset + *len * std::mem::size_of::<T>()]),
        }
    }

    /// Whether the array sits in a huge-page mapping (for tests).
    #[cfg(test)]
    pub(crate) fn is_mapped(&self) -> bool {
        !matches!(self.storage, Storage::Vec(_))
    }
}

impl<T: Pod> Default for HugeBuf<T> {
    fn default() -> Self {
        Self {
            storage: Storage::Vec(Vec::new()),
        }
    }
}

impl<T: Pod> Clone for HugeBuf<T> {
    fn clone(&self) -> Self {
        Self::from_slice(self.as_slice())
    }
}

impl<T: Pod> std::fmt::Debug for HugeBuf<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "HugeBuf({} x {})", self.as_slice().len(), std::any::type_name::<T>())
    }
}

impl<T: Pod> std::ops::Deref for HugeBuf<T> {
    type Target = [T];
    #[inline(always)]
    fn deref(&self) -> &[T] {
        self.as_slice()
    }
}

impl<T: Pod> std::ops::DerefMut for HugeBuf<T> {
    #[inline(always)]
    fn deref_mut(&mut self) -> &mut [T] {
        self.as_mut_slice()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_and_large_buffers_hold_what_is_written() {
        for len in [0usize, 1, 1000, 3 << 20] {
            let mut buf = HugeBuf::<u32>::zeroed(len);
            assert_eq!(buf.len(), len);
            assert!(buf.iter().all(|&x| x == 0));
            for (i, x) in buf.iter_mut().enumerate() {
                *x = i as u32 ^ 0x5555;
            }
            let copy = buf.clone();
            assert!(copy.iter().enumerate().all(|(i, &x)| x == i as u32 ^ 0x5555), "{len}");
            #[cfg(target_os = "linux")]
            assert_eq!(buf.is_mapped(), len * 4 >= HUGE_PAGE, "{len}");
            if buf.is_mapped() {
                assert_eq!(buf.as_ptr() as usize % (1 << 21), 0);
            }
        }
        let from = HugeBuf::from_slice(&[1u64, 2, 3]);
        assert_eq!(&*from, &[1, 2, 3]);
    }
}
