//! Dense row-major tensors.
//!
//! A [`Tensor`] is a shape plus a flat `Vec` of elements in row-major order. Image batches use
//! NCHW: element `(n, c, h, w)` of a `[N, C, H, W]` tensor is at
//! `((n * C + c) * H + h) * W + w`. The element type is generic over [`Float`] so that the same
//! code runs in `f32` (training, inference) and in `f64` (gradient checks).

use crate::error::{Error, Result};
use crate::recycle;
use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, Mul, MulAssign, Neg, Sub, SubAssign};

/// The element types a tensor can hold: `f32` and `f64`.
pub trait Float:
    faer::traits::ComplexField
    + Copy
    + Default
    + Debug
    + PartialOrd
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + std::iter::Sum
{
    /// Additive identity.
    const ZERO: Self;
    /// Multiplicative identity.
    const ONE: Self;
    /// Name used in error messages and reports.
    const NAME: &'static str;
    /// Conversion from `f64` (rounding for `f32`).
    fn from_f64(x: f64) -> Self;
    /// Conversion to `f64` (exact).
    fn to_f64(self) -> f64;
    /// `e^self`.
    fn exp(self) -> Self;
    /// Natural logarithm.
    fn ln(self) -> Self;
    /// Square root.
    fn sqrt(self) -> Self;
    /// Larger of two values (NaN-propagation is not relied upon).
    fn max(self, other: Self) -> Self;
    /// Whether the value is neither infinite nor NaN.
    fn is_finite(self) -> bool;
}

macro_rules! impl_float {
    ($t:ty, $name:literal) => {
        impl Float for $t {
            const ZERO: Self = 0.0;
            const ONE: Self = 1.0;
            const NAME: &'static str = $name;
            #[inline]
            fn from_f64(x: f64) -> Self {
                x as $t
            }
            #[inline]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[inline]
            fn exp(self) -> Self {
                <$t>::exp(self)
            }
            #[inline]
            fn ln(self) -> Self {
                <$t>::ln(self)
            }
            #[inline]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline]
            fn max(self, other: Self) -> Self {
                <$t>::max(self, other)
            }
            #[inline]
            fn is_finite(self) -> bool {
                <$t>::is_finite(self)
            }
        }
    };
}
impl_float!(f32, "f32");
impl_float!(f64, "f64");

/// A dense row-major tensor. Dropping one hands a large single-precision buffer to
/// [`crate::recycle`] when a binary has enabled it, and the operations below that write every
/// element of a new tensor take their buffer from there.
#[derive(Debug, PartialEq)]
pub struct Tensor<T: Float = f32> {
    shape: Vec<usize>,
    data: Vec<T>,
}

impl<T: Float> Drop for Tensor<T> {
    fn drop(&mut self) {
        recycle::give(&mut self.data);
    }
}

impl<T: Float> Clone for Tensor<T> {
    fn clone(&self) -> Self {
        Tensor { shape: self.shape.clone(), data: written(self.len(), |d| d.copy_from_slice(&self.data)) }
    }
}

/// A buffer of `n` elements, every one of which `fill` writes.
fn written<T: Float>(n: usize, fill: impl FnOnce(&mut [T])) -> Vec<T> {
    let mut data = recycle::take_overwritten(n);
    fill(&mut data);
    data
}

impl<T: Float> Tensor<T> {
    /// A tensor of zeros.
    pub fn zeros(shape: &[usize]) -> Self {
        Self::full(shape, T::ZERO)
    }

    /// A tensor filled with one value.
    pub fn full(shape: &[usize], value: T) -> Self {
        Tensor { shape: shape.to_vec(), data: vec![value; shape.iter().product()] }
    }

    /// A scalar (shape `[]`).
    pub fn scalar(value: T) -> Self {
        Tensor { shape: vec![], data: vec![value] }
    }

    /// Wraps a buffer; fails if its length is not the product of the shape.
    pub fn from_vec(shape: &[usize], data: Vec<T>) -> Result<Self> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(Error::shape(
                "Tensor::from_vec",
                &[shape],
                format!("shape holds {n} elements but the buffer has {}", data.len()),
            ));
        }
        Ok(Tensor { shape: shape.to_vec(), data })
    }

    /// Stacks tensors of one shape `S` along a new first axis into `[len, S…]` (a batch).
    pub fn stack<'a>(items: impl IntoIterator<Item = &'a Tensor<T>>) -> Result<Self> {
        let mut items = items.into_iter().peekable();
        let first = items.peek().ok_or_else(|| Error::shape("Tensor::stack", &[], "nothing to stack"))?;
        let shape = first.shape.clone();
        let items: Vec<&Tensor<T>> = items.collect();
        for t in &items {
            t.expect_shape("Tensor::stack", &shape)?;
        }
        let each = items[0].len();
        let data = written(items.len() * each, |d| {
            d.chunks_exact_mut(each.max(1)).zip(&items).for_each(|(d, t)| d.copy_from_slice(&t.data))
        });
        let mut stacked = vec![items.len()];
        stacked.extend(shape);
        Tensor::from_vec(&stacked, data)
    }

    /// The shape.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the tensor has no elements.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The elements in row-major order.
    pub fn data(&self) -> &[T] {
        &self.data
    }

    /// Mutable elements in row-major order.
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }

    /// Consumes the tensor, returning its buffer.
    pub fn into_data(mut self) -> Vec<T> {
        std::mem::take(&mut self.data)
    }

    /// The same elements under another shape with the same element count.
    pub fn reshape(self, shape: &[usize]) -> Result<Self> {
        let n: usize = shape.iter().product();
        if n != self.data.len() {
            return Err(Error::shape("Tensor::reshape", &[&self.shape, shape], "element counts differ"));
        }
        Ok(Tensor { shape: shape.to_vec(), data: self.into_data() })
    }

    /// Converts every element to another float type.
    pub fn cast<U: Float>(&self) -> Tensor<U> {
        Tensor { shape: self.shape.clone(), data: self.data.iter().map(|&x| U::from_f64(x.to_f64())).collect() }
    }

    /// The four dimensions of an NCHW tensor, or a shape error naming `op`.
    pub fn dims4(&self, op: &'static str) -> Result<[usize; 4]> {
        match self.shape[..] {
            [n, c, h, w] => Ok([n, c, h, w]),
            _ => Err(Error::shape(op, &[&self.shape], "expected a 4-d NCHW tensor")),
        }
    }

    /// Fails with a shape error naming `op` unless `self` has exactly `shape`.
    pub fn expect_shape(&self, op: &'static str, shape: &[usize]) -> Result<()> {
        if self.shape != shape {
            return Err(Error::shape(op, &[&self.shape, shape], "got the first shape, expected the second"));
        }
        Ok(())
    }

    /// Euclidean norm, accumulated in `f64`.
    pub fn norm(&self) -> f64 {
        self.data
            .iter()
            .map(|&x| {
                let x = x.to_f64();
                x * x
            })
            .sum::<f64>()
            .sqrt()
    }

    /// Largest absolute element-wise difference to another tensor of the same shape.
    pub fn max_abs_diff(&self, other: &Tensor<T>) -> Result<f64> {
        if self.shape != other.shape {
            return Err(Error::shape("Tensor::max_abs_diff", &[&self.shape, &other.shape], "shapes differ"));
        }
        Ok(self.data.iter().zip(&other.data).map(|(&a, &b)| (a.to_f64() - b.to_f64()).abs()).fold(0.0, f64::max))
    }

    /// `f(x)` element-wise.
    pub fn map(&self, f: impl Fn(T) -> T) -> Tensor<T> {
        let data = written(self.len(), |d| d.iter_mut().zip(&self.data).for_each(|(d, &x)| *d = f(x)));
        Tensor { shape: self.shape.clone(), data }
    }

    /// `f(a, b)` element-wise over two tensors of one shape; a shape error naming `op` otherwise.
    pub fn zip_map(&self, other: &Tensor<T>, op: &'static str, f: impl Fn(T, T) -> T) -> Result<Tensor<T>> {
        if self.shape != other.shape {
            return Err(Error::shape(op, &[&self.shape, &other.shape], "operands must have the same shape"));
        }
        let pairs = self.data.iter().zip(&other.data);
        let data = written(self.len(), |d| d.iter_mut().zip(pairs).for_each(|(d, (&a, &b))| *d = f(a, b)));
        Ok(Tensor { shape: self.shape.clone(), data })
    }

    /// `f(x, per[c])` for every element `x` of an NCHW tensor, `per` holding one value per channel
    /// (`[C]`); a shape error naming `op` otherwise.
    pub fn map_channels(&self, per: &Tensor<T>, op: &'static str, f: impl Fn(T, T) -> T) -> Result<Tensor<T>> {
        let [_, c, h, w] = self.channel_operand(per, op)?;
        let mut out = self.clone();
        for (i, plane) in out.data.chunks_mut(h * w).enumerate() {
            let p = per.data[i % c];
            plane.iter_mut().for_each(|v| *v = f(*v, p));
        }
        Ok(out)
    }

    /// Checks that `per` is a `[C]` vector for this NCHW tensor; returns the four dimensions.
    fn channel_operand(&self, per: &Tensor<T>, op: &'static str) -> Result<[usize; 4]> {
        let dims = self.dims4(op)?;
        if per.shape != [dims[1]] {
            return Err(Error::shape(
                op,
                &[&self.shape, &per.shape],
                format!("the per-channel operand must have shape [{}]", dims[1]),
            ));
        }
        Ok(dims)
    }

    /// The sum of each channel of an NCHW tensor over the batch and the map, `[C]` (each plane
    /// summed in order, then the planes of a channel in batch order).
    pub fn sum_channels(&self, op: &'static str) -> Result<Tensor<T>> {
        let [_, c, h, w] = self.dims4(op)?;
        let mut sums = vec![T::ZERO; c];
        for (i, plane) in self.data.chunks(h * w).enumerate() {
            sums[i % c] += plane.iter().copied().sum::<T>();
        }
        Tensor::from_vec(&[c], sums)
    }

    /// Channels `start .. start + len` of an NCHW tensor.
    pub fn channels(&self, start: usize, len: usize) -> Result<Tensor<T>> {
        let [n, c, h, w] = self.dims4("slice_channels")?;
        if len == 0 || start + len > c {
            return Err(Error::shape(
                "slice_channels",
                &[&self.shape],
                format!("channels {start}..{} are not inside 0..{c}", start + len),
            ));
        }
        let hw = h * w;
        let data = written(n * len * hw, |d| {
            for (s, d) in d.chunks_exact_mut(len * hw).enumerate() {
                d.copy_from_slice(&self.data[(s * c + start) * hw..(s * c + start + len) * hw]);
            }
        });
        Tensor::from_vec(&[n, len, h, w], data)
    }

    /// NCHW tensors of one batch and map size, concatenated along channels.
    pub fn concat_channels(items: &[&Tensor<T>]) -> Result<Tensor<T>> {
        let op = "concat";
        let first = items.first().ok_or_else(|| Error::shape(op, &[], "needs at least one operand"))?;
        let [n, _, h, w] = first.dims4(op)?;
        let mut total_c = 0;
        for t in items {
            let [tn, tc, th, tw] = t.dims4(op)?;
            if (tn, th, tw) != (n, h, w) {
                let shapes: Vec<&[usize]> = items.iter().map(|t| t.shape()).collect();
                return Err(Error::shape(op, &shapes, "batch and spatial sizes must agree"));
            }
            total_c += tc;
        }
        let data = written(n * total_c * h * w, |d| {
            let mut at = 0;
            for s in 0..n {
                for t in items {
                    let len = t.shape[1] * h * w;
                    d[at..at + len].copy_from_slice(&t.data[s * len..(s + 1) * len]);
                    at += len;
                }
            }
        });
        Tensor::from_vec(&[n, total_c, h, w], data)
    }

    /// Index of the first non-finite element, if any.
    pub fn first_non_finite(&self) -> Option<usize> {
        self.data.iter().position(|x| !x.is_finite())
    }
}

/// Splits a flat index into its multi-index for `shape` (for error messages).
pub fn unravel(mut index: usize, shape: &[usize]) -> Vec<usize> {
    let mut out = vec![0; shape.len()];
    for (slot, &d) in out.iter_mut().zip(shape).rev() {
        *slot = index % d.max(1);
        index /= d.max(1);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_vec_checks_length() {
        assert!(Tensor::<f32>::from_vec(&[2, 3], vec![0.0; 6]).is_ok());
        let err = Tensor::<f32>::from_vec(&[2, 3], vec![0.0; 5]).unwrap_err();
        assert!(err.to_string().contains("Tensor::from_vec"), "{err}");
    }

    #[test]
    fn stack_adds_a_batch_axis_and_checks_shapes() {
        let a = Tensor::<f32>::from_vec(&[2], vec![1.0, 2.0]).unwrap();
        let b = Tensor::<f32>::from_vec(&[2], vec![3.0, 4.0]).unwrap();
        let s = Tensor::stack([&a, &b]).unwrap();
        assert_eq!((s.shape(), s.data()), (&[2, 2][..], &[1.0, 2.0, 3.0, 4.0][..]));
        assert!(Tensor::stack([&a, &Tensor::zeros(&[3])]).is_err());
        assert!(Tensor::<f32>::stack([]).is_err());
    }

    #[test]
    fn channel_helpers_slice_concat_and_reduce_nchw_tensors() {
        // [2, 3, 1, 2]: sample s, channel c, cell p holds 100·s + 10·c + p.
        let data = (0..2).flat_map(|s| (0..3).flat_map(move |c| (0..2).map(move |p| (100 * s + 10 * c + p) as f64)));
        let x = Tensor::from_vec(&[2, 3, 1, 2], data.collect()).unwrap();
        let mid = x.channels(1, 1).unwrap();
        assert_eq!(mid.data(), &[10.0, 11.0, 110.0, 111.0]);
        let (a, b) = (x.channels(0, 1).unwrap(), x.channels(1, 2).unwrap());
        assert_eq!(Tensor::concat_channels(&[&a, &b]).unwrap(), x);
        assert!(x.channels(2, 2).is_err() && Tensor::concat_channels(&[&x, &Tensor::zeros(&[1, 1, 1, 2])]).is_err());
        // Per channel: 0+1+100+101, 10+11+110+111, 20+21+120+121.
        assert_eq!(x.sum_channels("t").unwrap().data(), &[202.0, 242.0, 282.0]);
        let gain = Tensor::from_vec(&[3], vec![1.0, 0.0, -1.0]).unwrap();
        let y = x.map_channels(&gain, "t", |v, g| v * g).unwrap();
        assert_eq!(y.channels(2, 1).unwrap().data(), &[-20.0, -21.0, -120.0, -121.0]);
        assert!(x.map_channels(&Tensor::zeros(&[2]), "t", |v, _| v).unwrap_err().to_string().contains("[3]"));
        assert_eq!(x.zip_map(&x, "t", |a, b| a - b).unwrap(), Tensor::zeros(&[2, 3, 1, 2]));
        assert_eq!(x.map(|v| -v).zip_map(&x, "t", |a, b| a + b).unwrap(), Tensor::zeros(&[2, 3, 1, 2]));
    }

    #[test]
    fn unravel_inverts_row_major_layout() {
        let shape = [2, 3, 4];
        let idx = (3 + 2) * 4 + 3; // (1, 2, 3)
        assert_eq!(unravel(idx, &shape), vec![1, 2, 3]);
    }
}
