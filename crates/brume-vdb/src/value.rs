//! Voxel value types and how they are stored in a file.

use crate::cursor::{le_f16, le_f32, le_f64};
use crate::grid::{ValueRange, finite_range};

/// How one scalar component is stored in the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scalar {
    /// IEEE half (grids saved with `saveFloatAsHalf`).
    F16,
    /// `float`.
    F32,
    /// `double`.
    F64,
}

impl Scalar {
    /// Bytes per component.
    pub fn size(self) -> usize {
        match self {
            Scalar::F16 => 2,
            Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    /// Decodes the component at byte `at`.
    fn read(self, bytes: &[u8], at: usize) -> f32 {
        match self {
            Scalar::F16 => le_f16(bytes, at),
            Scalar::F32 => le_f32(bytes, at),
            Scalar::F64 => le_f64(bytes, at) as f32,
        }
    }
}

mod sealed {
    pub trait Sealed {}
    impl Sealed for f32 {}
    impl Sealed for [f32; 3] {}
}

/// A voxel value type of a [`crate::SparseGrid`]: `f32` (float, half and double grids) or
/// `[f32; 3]` (vec3s grids). Sealed: the reader knows how to decode exactly these.
pub trait GridValue: sealed::Sealed + Copy + PartialEq + std::fmt::Debug + Send + Sync + 'static {
    /// Number of scalar components.
    const COMPONENTS: usize;
    /// Decodes one value stored with `scalar` components at the start of `bytes`.
    #[doc(hidden)]
    fn decode(bytes: &[u8], scalar: Scalar) -> Self;
    /// The component-wise negation (OpenVDB's `math::negative`).
    fn negate(self) -> Self;
    /// Whether every component is finite.
    fn is_finite_value(self) -> bool;
    /// Whether a component is finite and below zero (`-0.0`, NaN and `-inf` are not: the
    /// non-finite ones are counted as such).
    fn is_negative_value(self) -> bool;
    /// Bitwise equality (NaN-safe), used to share identical tile values.
    fn same_bits(self, other: Self) -> bool;
    /// The range of the finite values of a leaf (empty for vectors).
    #[doc(hidden)]
    fn leaf_range(values: &[Self]) -> ValueRange;
}

impl GridValue for f32 {
    const COMPONENTS: usize = 1;
    fn decode(bytes: &[u8], scalar: Scalar) -> Self {
        scalar.read(bytes, 0)
    }
    fn negate(self) -> Self {
        -self
    }
    fn is_finite_value(self) -> bool {
        self.is_finite()
    }
    fn is_negative_value(self) -> bool {
        self < 0.0 && self.is_finite()
    }
    fn same_bits(self, other: Self) -> bool {
        self.to_bits() == other.to_bits()
    }
    fn leaf_range(values: &[Self]) -> ValueRange {
        finite_range(values)
    }
}

impl GridValue for [f32; 3] {
    const COMPONENTS: usize = 3;
    fn decode(bytes: &[u8], scalar: Scalar) -> Self {
        let step = scalar.size();
        [scalar.read(bytes, 0), scalar.read(bytes, step), scalar.read(bytes, 2 * step)]
    }
    fn negate(self) -> Self {
        [-self[0], -self[1], -self[2]]
    }
    fn is_finite_value(self) -> bool {
        self.iter().all(|c| c.is_finite())
    }
    fn is_negative_value(self) -> bool {
        self.iter().any(|c| *c < 0.0 && c.is_finite())
    }
    fn same_bits(self, other: Self) -> bool {
        self.iter().zip(other.iter()).all(|(a, b)| a.to_bits() == b.to_bits())
    }
    fn leaf_range(_values: &[Self]) -> ValueRange {
        ValueRange::EMPTY
    }
}

/// Bytes of one value of `T` stored with `scalar` components.
pub(crate) fn stored_size<T: GridValue>(scalar: Scalar) -> usize {
    T::COMPONENTS * scalar.size()
}
