//! MATLAB level-5 MAT-files: the reader for the authors' inputs and a writer for our outputs.
//!
//! The format is specified in MathWorks, *MAT-File Format* (the "Level 5 MAT-File Format"
//! chapter). A file is a 128-byte header — 116 bytes of descriptive text, an 8-byte subsystem
//! offset, the version `0x0100` and the endian indicator `IM` (little-endian writer) — followed
//! by data elements. Every data element starts with an 8-byte tag (`u32` type, `u32` byte count)
//! and is padded to a multiple of 8 bytes inside a matrix; when the payload is at most 4 bytes,
//! the *small element* form packs the byte count into the upper 16 bits of the type word and the
//! payload into the second word. A variable is an `miMATRIX` element holding, in order, the array
//! flags (`miUINT32`: class in the low byte, complex bit `0x0800`), the dimensions (`miINT32`),
//! the name (`miINT8`) and the real part, which may be stored in any numeric type (MATLAB and
//! scipy shrink e.g. a double array of small integers to `miUINT8`). An `miCOMPRESSED` element
//! is a zlib stream holding one more data element.
//!
//! MAT data is column-major; this module hands out numpy's view of it: [`MatVar::dims`] is the
//! shape as stored (what `scipy.io.loadmat` reports) and the data is row-major, so element
//! `[c, i, j]` of a `(5, 80, 80)` array is `data[(c * 80 + i) * 80 + j]`. Real numeric classes
//! are supported (`single` stays `f32`, every other class becomes `f64`); complex, sparse, cell,
//! struct, object and character variables are skipped while reading and named in an error only
//! when asked for. Every malformed input gives [`Error::Format`], never a panic.

use crate::error::{Error, Result};
use std::io::Read;
use std::path::{Path, PathBuf};

const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MX_DOUBLE: u32 = 6;
const MX_SINGLE: u32 = 7;
const FLAG_COMPLEX: u32 = 0x0800;
const HEADER_LEN: usize = 128;
const HEADER_TEXT: &str = "MATLAB 5.0 MAT-file, written by kinirl";

/// The elements of a numeric variable.
#[derive(Clone, Debug, PartialEq)]
pub enum MatData {
    /// Double precision (also every integer class, converted).
    F64(Vec<f64>),
    /// Single precision.
    F32(Vec<f32>),
}

/// One named numeric array.
#[derive(Clone, Debug, PartialEq)]
pub struct MatVar {
    /// Variable name.
    pub name: String,
    /// Shape in numpy order (MATLAB stores at least two dimensions: scalars are `[1, 1]`).
    pub dims: Vec<usize>,
    /// Elements in row-major order.
    pub data: MatData,
}

impl MatVar {
    /// A single-precision variable (`data` row-major over `dims`).
    pub fn f32(name: impl Into<String>, dims: &[usize], data: Vec<f32>) -> Self {
        MatVar { name: name.into(), dims: dims.to_vec(), data: MatData::F32(data) }
    }

    /// A double-precision variable (`data` row-major over `dims`).
    pub fn f64(name: impl Into<String>, dims: &[usize], data: Vec<f64>) -> Self {
        MatVar { name: name.into(), dims: dims.to_vec(), data: MatData::F64(data) }
    }

    /// The elements as `f64` (exact).
    pub fn to_f64_vec(&self) -> Vec<f64> {
        match &self.data {
            MatData::F64(v) => v.clone(),
            MatData::F32(v) => v.iter().map(|&x| f64::from(x)).collect(),
        }
    }

    /// The elements as `f32` (rounded for double variables).
    pub fn to_f32_vec(&self) -> Vec<f32> {
        match &self.data {
            MatData::F64(v) => v.iter().map(|&x| x as f32).collect(),
            MatData::F32(v) => v.clone(),
        }
    }

    /// Checks that the variable can be written: an ASCII name, dims that fit MATLAB's `i32`
    /// and hold exactly the number of elements present.
    pub fn check(&self) -> Result<()> {
        let what = || format!("MAT variable `{}`", self.name);
        if self.name.is_empty() || !self.name.bytes().all(|b| b.is_ascii_graphic()) {
            return Err(Error::invalid(what(), "the name must be non-empty printable ASCII"));
        }
        let len = match &self.data {
            MatData::F64(v) => v.len(),
            MatData::F32(v) => v.len(),
        };
        let count = self.dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d));
        if count != Some(len) || self.dims.iter().any(|&d| i32::try_from(d).is_err()) {
            return Err(Error::invalid(what(), format!("dims {:?} do not describe its {len} elements", self.dims)));
        }
        Ok(())
    }
}

/// The variables of one MAT-file.
#[derive(Clone, Debug)]
pub struct MatFile {
    /// Where the file was read from (used in error messages).
    pub path: PathBuf,
    /// The numeric variables, in file order.
    pub vars: Vec<MatVar>,
    /// Variables that were present but not numeric and real: `(name, what they are)`.
    pub unsupported: Vec<(String, String)>,
}

impl MatFile {
    /// Reads and parses a MAT-file.
    pub fn read(path: &Path) -> Result<MatFile> {
        MatFile::parse(path, &crate::io::read(path)?)
    }

    /// Parses the bytes of a MAT-file; `path` is only used in error messages.
    pub fn parse(path: &Path, bytes: &[u8]) -> Result<MatFile> {
        let file = Cursor { path, buf: bytes, inflated_from: None };
        file.check_header()?;
        let mut out = MatFile { path: path.to_path_buf(), vars: Vec::new(), unsupported: Vec::new() };
        let mut pos = HEADER_LEN;
        while pos < bytes.len() {
            // Top-level elements are not padded (a compressed element has its raw length).
            let el = file.element(pos, bytes.len(), false)?;
            let parsed = match el.ty {
                MI_MATRIX => file.matrix(el.start, el.end)?,
                MI_COMPRESSED => {
                    let inner = file.inflate(pos, &bytes[el.start..el.end])?;
                    let cur = Cursor { path, buf: &inner, inflated_from: Some(pos) };
                    let iel = cur.element(0, inner.len(), false)?;
                    if iel.ty != MI_MATRIX {
                        return Err(cur.err(0, format!("compressed element holds type {} instead of miMATRIX", iel.ty)));
                    }
                    cur.matrix(iel.start, iel.end)?
                }
                ty => return Err(file.err(pos, format!("unexpected top-level data element type {ty}"))),
            };
            match parsed {
                Ok(var) => out.vars.push(var),
                Err(skipped) => out.unsupported.push(skipped),
            }
            pos = el.next;
        }
        Ok(out)
    }

    /// The variable called `name`.
    pub fn get(&self, name: &str) -> Result<&MatVar> {
        if let Some(v) = self.vars.iter().find(|v| v.name == name) {
            return Ok(v);
        }
        let detail = match self.unsupported.iter().find(|(n, _)| n == name) {
            Some((_, kind)) => format!("{kind} variables are not supported"),
            None => {
                let names: Vec<&str> = self.vars.iter().map(|v| v.name.as_str()).collect();
                format!("no such variable (the file has {names:?})")
            }
        };
        Err(Error::format(&self.path, format!("variable `{name}`"), detail))
    }

    /// The variable called `name`, checked to have exactly `dims` (`usize::MAX` in a slot
    /// accepts any size there).
    pub fn get_shaped(&self, name: &str, dims: &[usize]) -> Result<&MatVar> {
        let var = self.get(name)?;
        let fits = var.dims.len() == dims.len() && var.dims.iter().zip(dims).all(|(&a, &e)| e == usize::MAX || a == e);
        if !fits {
            let expected: Vec<String> =
                dims.iter().map(|&d| if d == usize::MAX { "*".into() } else { d.to_string() }).collect();
            return Err(Error::format(
                &self.path,
                format!("variable `{name}`"),
                format!("expected dims [{}], found {:?}", expected.join(", "), var.dims),
            ));
        }
        Ok(var)
    }
}

/// Writes `vars` as an uncompressed level-5 MAT-file (what `scipy.io.savemat` writes by
/// default), atomically. Identical input gives byte-identical files.
pub fn write_mat(path: &Path, vars: &[MatVar]) -> Result<()> {
    for v in vars {
        v.check()?;
    }
    crate::io::write_atomic(path, &to_bytes(vars))
}

/// The bytes of an uncompressed level-5 MAT-file holding `vars`.
///
/// # Panics
/// If a variable fails [`MatVar::check`] or is larger than 4 GiB; [`write_mat`] reports those
/// as errors instead.
pub fn to_bytes(vars: &[MatVar]) -> Vec<u8> {
    let mut out = format!("{HEADER_TEXT:<116}").into_bytes();
    out.extend_from_slice(&[0; 8]); // no subsystem data
    out.extend_from_slice(&0x0100u16.to_le_bytes());
    out.extend_from_slice(b"IM");
    for var in vars {
        if let Err(e) = var.check() {
            panic!("mat::to_bytes: {e}");
        }
        // MATLAB arrays have at least two dimensions; scipy writes 1-d arrays as 1 x n.
        let dims = match var.dims[..] {
            [] => vec![1, 1],
            [n] => vec![1, n],
            _ => var.dims.clone(),
        };
        let (class, ty, data) = match &var.data {
            MatData::F32(v) => (MX_SINGLE, MI_SINGLE, le_bytes(&to_column_major(&dims, v), f32::to_le_bytes)),
            MatData::F64(v) => (MX_DOUBLE, MI_DOUBLE, le_bytes(&to_column_major(&dims, v), f64::to_le_bytes)),
        };
        let mut body = Vec::with_capacity(data.len() + 64);
        push_element(&mut body, MI_UINT32, &[class.to_le_bytes(), [0; 4]].concat());
        let dims_bytes: Vec<u8> = dims.iter().flat_map(|&d| (d as i32).to_le_bytes()).collect();
        push_element(&mut body, MI_INT32, &dims_bytes);
        push_element(&mut body, MI_INT8, var.name.as_bytes());
        push_element(&mut body, ty, &data);
        let len = u32::try_from(body.len()).expect("MAT variables are limited to 4 GiB");
        out.extend_from_slice(&MI_MATRIX.to_le_bytes());
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&body);
    }
    out
}

/// Appends one sub-element, in the small form when its payload has 1 to 4 bytes.
fn push_element(out: &mut Vec<u8>, ty: u32, payload: &[u8]) {
    let len = u32::try_from(payload.len()).expect("MAT elements are limited to 4 GiB");
    if (1..=4).contains(&len) {
        out.extend_from_slice(&((len << 16) | ty).to_le_bytes());
    } else {
        out.extend_from_slice(&ty.to_le_bytes());
        out.extend_from_slice(&len.to_le_bytes());
    }
    out.extend_from_slice(payload);
    out.resize(out.len().next_multiple_of(8), 0);
}

fn le_bytes<T: Copy, const N: usize>(v: &[T], f: fn(T) -> [u8; N]) -> Vec<u8> {
    v.iter().flat_map(|&x| f(x)).collect()
}

/// Strides of a column-major array with these dims.
fn fortran_strides(dims: &[usize]) -> Vec<usize> {
    let mut acc = 1;
    dims.iter()
        .map(|&d| {
            let s = acc;
            acc *= d;
            s
        })
        .collect()
}

/// Row-major walk over `dims`, reading `src[sum(i_k * strides_k)]`. The caller guarantees
/// that every such index is in bounds.
fn gather<T: Copy>(dims: &[usize], strides: &[usize], src: &[T]) -> Vec<T> {
    let total: usize = dims.iter().product();
    let mut out = Vec::with_capacity(total);
    let mut idx = vec![0usize; dims.len()];
    let mut offset = 0;
    for _ in 0..total {
        out.push(src[offset]);
        for k in (0..dims.len()).rev() {
            idx[k] += 1;
            offset += strides[k];
            if idx[k] < dims[k] {
                break;
            }
            offset -= strides[k] * dims[k];
            idx[k] = 0;
        }
    }
    out
}

/// Column-major data over `dims` → row-major.
fn to_row_major<T: Copy>(dims: &[usize], src: &[T]) -> Vec<T> {
    gather(dims, &fortran_strides(dims), src)
}

/// Row-major data over `dims` → column-major (a row-major walk over the reversed dims).
fn to_column_major<T: Copy>(dims: &[usize], src: &[T]) -> Vec<T> {
    let rev: Vec<usize> = dims.iter().rev().copied().collect();
    // The row-major strides of `dims`, reversed, are the column-major strides of `rev`.
    to_row_major(&rev, src)
}

/// A data element's type and payload range within its buffer.
struct Element {
    ty: u32,
    start: usize,
    end: usize,
    /// Offset just past the element (and its padding).
    next: usize,
}

/// A buffer being parsed: the file itself, or data inflated from a compressed element.
struct Cursor<'a> {
    path: &'a Path,
    buf: &'a [u8],
    /// Byte offset of the `miCOMPRESSED` element this buffer was inflated from.
    inflated_from: Option<usize>,
}

/// A parsed variable, or the name and kind of an unsupported one.
type Parsed = std::result::Result<MatVar, (String, String)>;

impl Cursor<'_> {
    fn err(&self, pos: usize, detail: impl Into<String>) -> Error {
        let what = match self.inflated_from {
            None => format!("byte offset {pos}"),
            Some(c) => format!("byte offset {pos} of the data inflated from byte offset {c}"),
        };
        Error::format(self.path, what, detail)
    }

    fn u32_at(&self, pos: usize) -> Option<u32> {
        let b = self.buf.get(pos..pos.checked_add(4)?)?;
        Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn check_header(&self) -> Result<()> {
        let Some(h) = self.buf.get(..HEADER_LEN) else {
            return Err(self.err(0, format!("{} bytes is shorter than the 128-byte MAT header", self.buf.len())));
        };
        match &h[126..128] {
            b"IM" => {}
            b"MI" => return Err(self.err(126, "big-endian MAT-files are not supported")),
            _ => return Err(self.err(126, "no endian indicator: not a level-5 MAT-file")),
        }
        match u16::from_le_bytes([h[124], h[125]]) {
            0x0100 => Ok(()),
            0x0200 => Err(self.err(124, "MAT v7.3 (HDF5) files are not supported; save with -v7 or scipy.io.savemat")),
            v => Err(self.err(124, format!("unknown MAT version {v:#06x}"))),
        }
    }

    /// The data element at `pos`, which must end by `limit`; `pad` rounds `next` up to 8 bytes.
    fn element(&self, pos: usize, limit: usize, pad: bool) -> Result<Element> {
        let (Some(w0), Some(w1)) = (self.u32_at(pos), self.u32_at(pos + 4)) else {
            return Err(self.err(pos, "truncated data element tag"));
        };
        if pos + 8 > limit {
            return Err(self.err(pos, "data element tag runs past the end of its matrix"));
        }
        if w0 >> 16 != 0 {
            let n = (w0 >> 16) as usize;
            if n > 4 {
                return Err(self.err(pos, format!("small data element claims {n} bytes (at most 4)")));
            }
            return Ok(Element { ty: w0 & 0xffff, start: pos + 4, end: pos + 4 + n, next: pos + 8 });
        }
        let start = pos + 8;
        let end = start.checked_add(w1 as usize).filter(|&e| e <= limit).ok_or_else(|| {
            self.err(pos, format!("data element of type {w0} claims {w1} bytes, only {} remain", limit - start))
        })?;
        // Padding is relative to the element: a compressed element may leave it unaligned.
        let next = if pad { (start + (w1 as usize).next_multiple_of(8)).min(limit) } else { end };
        Ok(Element { ty: w0, start, end, next })
    }

    /// Inflates a compressed element's payload (`data`, at `pos`) without trusting its claims:
    /// memory grows only with the data actually produced.
    fn inflate(&self, pos: usize, data: &[u8]) -> Result<Vec<u8>> {
        let mut z = flate2::read::ZlibDecoder::new(data);
        let mut tag = [0u8; 8];
        z.read_exact(&mut tag).map_err(|e| self.err(pos, format!("bad zlib stream: {e}")))?;
        let w0 = u32::from_le_bytes([tag[0], tag[1], tag[2], tag[3]]);
        let w1 = u32::from_le_bytes([tag[4], tag[5], tag[6], tag[7]]);
        let len = if w0 >> 16 != 0 { 0 } else { u64::from(w1) };
        let zerr = |e: std::io::Error| self.err(pos, format!("bad zlib stream: {e}"));
        let mut out = tag.to_vec();
        let mut element = z.take(len);
        element.read_to_end(&mut out).map_err(zerr)?;
        if (out.len() as u64) < 8 + len {
            return Err(
                self.err(pos, format!("compressed element inflates to {} bytes, its tag needs {}", out.len(), 8 + len))
            );
        }
        // Inflate the rest (without keeping it) so that the zlib checksum is verified.
        std::io::copy(&mut element.into_inner(), &mut std::io::sink()).map_err(zerr)?;
        Ok(out)
    }

    /// Parses the payload `start..end` of an `miMATRIX` element.
    fn matrix(&self, start: usize, end: usize) -> Result<Parsed> {
        let flags = self.element(start, end, true)?;
        let Some(flag_word) =
            self.u32_at(flags.start).filter(|_| flags.ty == MI_UINT32 && flags.end - flags.start == 8)
        else {
            return Err(self.err(flags.start, "array flags are not 8 bytes of miUINT32"));
        };
        let dims_el = self.element(flags.next, end, true)?;
        let dims_bytes = &self.buf[dims_el.start..dims_el.end];
        if dims_el.ty != MI_INT32 || dims_bytes.len() < 8 || !dims_bytes.len().is_multiple_of(4) {
            return Err(self.err(dims_el.start, "dimensions are not at least two miINT32 values"));
        }
        let dims = dims_bytes
            .chunks_exact(4)
            .map(|c| usize::try_from(i32::from_le_bytes([c[0], c[1], c[2], c[3]])))
            .collect::<std::result::Result<Vec<usize>, _>>()
            .map_err(|_| self.err(dims_el.start, "negative dimension"))?;
        let name_el = self.element(dims_el.next, end, true)?;
        if name_el.ty != MI_INT8 && name_el.ty != MI_UINT8 {
            return Err(self.err(name_el.start, format!("array name has type {} instead of miINT8", name_el.ty)));
        }
        let name = String::from_utf8_lossy(&self.buf[name_el.start..name_el.end]).into_owned();
        let class = flag_word & 0xff;
        let kind = match class {
            1 => "cell",
            2 => "struct",
            3 => "object",
            4 => "character",
            5 => "sparse",
            6..=15 if flag_word & FLAG_COMPLEX != 0 => "complex",
            6..=15 => "",
            _ => return Err(self.err(flags.start, format!("variable `{name}` has unknown class {class}"))),
        };
        if !kind.is_empty() {
            return Ok(Err((name, kind.to_string())));
        }
        let bad = |detail: String| Error::format(self.path, format!("variable `{name}`"), detail);
        let real = self.element(name_el.next, end, true)?;
        let raw = &self.buf[real.start..real.end];
        let values = decode(real.ty, raw).ok_or_else(|| {
            bad(format!("data of type {} is not a whole number of numeric values ({} bytes)", real.ty, raw.len()))
        })?;
        let count = dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d));
        if count != Some(values.len()) {
            return Err(bad(format!("dims {dims:?} do not match its {} elements", values.len())));
        }
        let data = match (class, values) {
            (MX_SINGLE, Values::F32(v)) => MatData::F32(to_row_major(&dims, &v)),
            (MX_SINGLE, Values::F64(v)) => {
                MatData::F32(to_row_major(&dims, &v).into_iter().map(|x| x as f32).collect())
            }
            (_, Values::F32(v)) => MatData::F64(to_row_major(&dims, &v).into_iter().map(f64::from).collect()),
            (_, Values::F64(v)) => MatData::F64(to_row_major(&dims, &v)),
        };
        Ok(Ok(MatVar { name, dims, data }))
    }
}

/// Decoded numeric payload: `miSINGLE` stays single, everything else is widened to `f64`.
enum Values {
    F32(Vec<f32>),
    F64(Vec<f64>),
}

impl Values {
    fn len(&self) -> usize {
        match self {
            Values::F32(v) => v.len(),
            Values::F64(v) => v.len(),
        }
    }
}

/// Decodes little-endian values of MAT type `ty`; `None` for a non-numeric type or a ragged length.
fn decode(ty: u32, raw: &[u8]) -> Option<Values> {
    fn conv<const N: usize, T>(raw: &[u8], f: impl Fn([u8; N]) -> T) -> Option<Vec<T>> {
        if !raw.len().is_multiple_of(N) {
            return None;
        }
        Some(
            raw.chunks_exact(N)
                .map(|c| {
                    let mut a = [0u8; N];
                    a.copy_from_slice(c);
                    f(a)
                })
                .collect(),
        )
    }
    // miINT8 1, miUINT8 2, miINT16 3, miUINT16 4, miINT32 5, miUINT32 6, miINT64 12, miUINT64 13
    let f64s = match ty {
        1 => conv(raw, |b: [u8; 1]| f64::from(i8::from_le_bytes(b))),
        2 => conv(raw, |b: [u8; 1]| f64::from(b[0])),
        3 => conv(raw, |b| f64::from(i16::from_le_bytes(b))),
        4 => conv(raw, |b| f64::from(u16::from_le_bytes(b))),
        5 => conv(raw, |b| f64::from(i32::from_le_bytes(b))),
        6 => conv(raw, |b| f64::from(u32::from_le_bytes(b))),
        MI_SINGLE => return conv(raw, f32::from_le_bytes).map(Values::F32),
        MI_DOUBLE => conv(raw, f64::from_le_bytes),
        12 => conv(raw, |b| i64::from_le_bytes(b) as f64),
        13 => conv(raw, |b| u64::from_le_bytes(b) as f64),
        _ => None,
    };
    f64s.map(Values::F64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    /// A file of the authors' published example data, or `None` (said loudly) when absent.
    fn reference_file(name: &str) -> Option<PathBuf> {
        crate::io::reference_dir_for_test(name).map(|d| d.join("upstream-example").join(name))
    }

    fn temp_path(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("kinirl-mat-{}-{name}", std::process::id()))
    }

    /// `feat[c, i, j] = 100 c + 10 i + j` over (3, 4, 5) and `traj[i, j] = 1000 i + j / 2`
    /// over (7, 2), plus a scalar (written with a small data element).
    fn sample_vars() -> Vec<MatVar> {
        let feat = (0..60).map(|k| (100 * (k / 20) + 10 * (k / 5 % 4) + k % 5) as f32).collect();
        let traj = (0..14).map(|k| 1000.0 * (k / 2) as f64 + 0.5 * (k % 2) as f64).collect();
        vec![
            MatVar::f32("feat", &[3, 4, 5], feat),
            MatVar::f64("future_traj", &[7, 2], traj),
            MatVar::f32("s", &[1, 1], vec![1.5]),
        ]
    }

    /// An `miMATRIX` element built from parts, for inputs our writer never produces.
    fn matrix_element(flags: u32, dims: &[i32], name: &str, ty: u32, data: &[u8]) -> Vec<u8> {
        let mut body = Vec::new();
        push_element(&mut body, MI_UINT32, &[flags.to_le_bytes(), [0; 4]].concat());
        let dims: Vec<u8> = dims.iter().flat_map(|d| d.to_le_bytes()).collect();
        push_element(&mut body, MI_INT32, &dims);
        push_element(&mut body, MI_INT8, name.as_bytes());
        push_element(&mut body, ty, data);
        let mut out = MI_MATRIX.to_le_bytes().to_vec();
        out.extend_from_slice(&(body.len() as u32).to_le_bytes());
        out.extend_from_slice(&body);
        out
    }

    fn format_err(result: Result<MatFile>) -> String {
        match result {
            Err(e @ Error::Format { .. }) => e.to_string(),
            other => panic!("expected a format error, got {other:?}"),
        }
    }

    #[test]
    fn round_trip_preserves_row_major_order() {
        let path = temp_path("roundtrip.mat");
        let vars = sample_vars();
        write_mat(&path, &vars).unwrap();
        let file = MatFile::read(&path).unwrap();
        assert_eq!(file.vars, vars);
        let feat = file.get_shaped("feat", &[3, 4, 5]).unwrap().to_f32_vec();
        for (c, i, j) in (0..3).flat_map(|c| (0..4).flat_map(move |i| (0..5).map(move |j| (c, i, j)))) {
            assert_eq!(feat[(c * 4 + i) * 5 + j], (100 * c + 10 * i + j) as f32);
        }
        let traj = file.get_shaped("future_traj", &[usize::MAX, 2]).unwrap().to_f64_vec();
        assert_eq!(traj[3 * 2 + 1], 3000.5);
        let bytes = std::fs::read(&path).unwrap();
        write_mat(&path, &vars).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), bytes, "a second write must be byte-identical");
        assert_eq!(to_bytes(&vars), bytes);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn writer_stores_column_major_and_a_scipy_like_header() {
        let bytes = to_bytes(&[MatVar::f64("a", &[2, 3], (0..6).map(f64::from).collect())]);
        assert!(bytes.starts_with(b"MATLAB 5.0 MAT-file"));
        assert_eq!(&bytes[116..128], &[0, 0, 0, 0, 0, 0, 0, 0, 0, 1, b'I', b'M']);
        // matrix tag 8, flags 16, dims 16, small name 8, data tag 8
        let data: Vec<f64> = bytes[184..].chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap())).collect();
        assert_eq!(data, [0.0, 3.0, 1.0, 4.0, 2.0, 5.0]);
        // 1-d arrays and scalars are written as 1 x n, as scipy does
        let one_d = MatFile::parse(Path::new("m"), &to_bytes(&[MatVar::f32("v", &[3], vec![1.0, 2.0, 3.0])]));
        assert_eq!(one_d.unwrap().vars[0].dims, [1, 3]);
        assert!(write_mat(&temp_path("bad.mat"), &[MatVar::f32("v", &[2, 2], vec![0.0; 3])]).is_err());
    }

    #[test]
    fn reads_the_authors_demo_input() {
        let Some(path) = reference_file("demo_input.mat") else {
            return;
        };
        let file = MatFile::read(&path).unwrap();
        let feat = file.get_shaped("feat", &[5, 80, 80]).unwrap();
        let MatData::F32(f) = &feat.data else { panic!("feat should be single precision") };
        assert_eq!(
            f[0..4].iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            [1136034227, 1136035734, 1136042813, 1136013060]
        );
        assert!((f[(2 * 80 + 3) * 80 + 7] - 141.19879).abs() < 1e-4);
        assert!((f[(4 * 80 + 79) * 80 + 1] - 62.52041).abs() < 1e-4);
        let sum: f64 = f.iter().map(|&x| f64::from(x)).sum();
        assert!((sum - 4857761.757788683).abs() < 1e-6 * sum, "{sum}");
        for (name, len, first) in [("past_traj", 50, [17.0, 13.0]), ("future_traj", 56, [40.0, 40.0])] {
            let t = file.get_shaped(name, &[len, 4]).unwrap();
            assert!(matches!(t.data, MatData::F64(_)));
            let t = t.to_f64_vec();
            assert_eq!(t[0..2], first);
            for k in 1..len {
                let step = (t[4 * k] - t[4 * k - 4]).abs() + (t[4 * k + 1] - t[4 * k - 3]).abs();
                assert_eq!(step, 1.0, "{name}: step {k} is not a 4-connected unit move");
            }
        }
    }

    #[test]
    fn reads_the_authors_normalisation_scalars() {
        let Some(path) = reference_file("data_mean_std.mat") else {
            return;
        };
        let file = MatFile::read(&path).unwrap();
        let expected = [
            ("variance_mean", 0x3f89af3a),
            ("red_mean", 0x42da2a96),
            ("green_mean", 0x42f0234b),
            ("blue_mean", 0x42a81732),
            ("variance_std", 0x3fce589a),
            ("red_std", 0x421ac9b6),
            ("blue_std", 0x4211cdb6),
            ("green_std", 0x41f76b16),
        ];
        assert_eq!(file.vars.len(), expected.len());
        for (name, bits) in expected {
            let v = file.get_shaped(name, &[1, 1]).unwrap();
            assert_eq!(v.data, MatData::F32(vec![f32::from_bits(bits)]), "{name}");
        }
        assert!((file.get("variance_mean").unwrap().to_f64_vec()[0] - 1.07566).abs() < 1e-5);
    }

    #[test]
    fn every_truncation_is_an_error_except_at_variable_boundaries() {
        let vars = sample_vars();
        let bytes = to_bytes(&vars);
        let boundaries: Vec<usize> = (0..vars.len()).map(|k| to_bytes(&vars[..k]).len()).collect();
        for cut in 0..bytes.len() {
            match boundaries.iter().position(|&b| b == cut) {
                Some(k) => assert_eq!(MatFile::parse(Path::new("t.mat"), &bytes[..cut]).unwrap().vars, vars[..k]),
                None => {
                    format_err(MatFile::parse(Path::new("t.mat"), &bytes[..cut]));
                }
            }
        }
        let Some(path) = reference_file("demo_input.mat") else {
            return;
        };
        let demo = std::fs::read(&path).unwrap();
        for cut in [0, 10, 127, 132, 136, 200, 65536, 128191, 128193, 129900, demo.len() - 1] {
            let msg = format_err(MatFile::parse(&path, &demo[..cut]));
            assert!(msg.contains("demo_input.mat"), "{msg}");
        }
        assert_eq!(MatFile::parse(&path, &demo[..128192]).unwrap().vars.len(), 1);
    }

    #[test]
    fn corrupted_dims_are_reported_with_the_variable() {
        let bytes = to_bytes(&[MatVar::f64("a", &[2, 3], vec![0.0; 6])]);
        let mut bad = bytes.clone();
        bad[160] = 3; // first dimension, after the matrix tag, the flags and the dims tag
        let msg = format_err(MatFile::parse(Path::new("d.mat"), &bad));
        assert!(msg.contains("variable `a`") && msg.contains("[3, 3]"), "{msg}");
        let mut neg = bytes.clone();
        neg[160..164].copy_from_slice(&(-2i32).to_le_bytes());
        assert!(format_err(MatFile::parse(Path::new("d.mat"), &neg)).contains("negative"));
        let mut big_endian = bytes.clone();
        big_endian[126..128].copy_from_slice(b"MI");
        assert!(format_err(MatFile::parse(Path::new("d.mat"), &big_endian)).contains("big-endian"));
        let mut huge = bytes;
        huge[132..136].copy_from_slice(&u32::MAX.to_le_bytes()); // matrix byte count
        format_err(MatFile::parse(Path::new("d.mat"), &huge));
    }

    #[test]
    fn lookups_name_the_file_variable_and_dims() {
        let file = MatFile::parse(Path::new("dir/x.mat"), &to_bytes(&sample_vars())).unwrap();
        let msg = file.get("nope").unwrap_err().to_string();
        assert!(msg.contains("dir/x.mat") && msg.contains("`nope`"), "{msg}");
        let msg = file.get_shaped("feat", &[3, 5, 4]).unwrap_err().to_string();
        assert!(msg.contains("x.mat") && msg.contains("`feat`"), "{msg}");
        assert!(msg.contains("expected dims [3, 5, 4]") && msg.contains("found [3, 4, 5]"), "{msg}");
        let msg = file.get_shaped("feat", &[usize::MAX, 5]).unwrap_err().to_string();
        assert!(msg.contains("[*, 5]"), "{msg}");
    }

    #[test]
    fn stored_types_are_converted_to_the_class_and_odd_classes_are_skipped() {
        let mut bytes = to_bytes(&[]);
        bytes.extend(matrix_element(MX_DOUBLE, &[1, 3], "u8s", MI_UINT8, &[1, 2, 250]));
        let i16s: Vec<u8> = [-3i16, 7].iter().flat_map(|x| x.to_le_bytes()).collect();
        bytes.extend(matrix_element(MX_SINGLE, &[2, 1], "i16s", 3, &i16s));
        bytes.extend(matrix_element(4, &[1, 2], "chars", 4, &[b'h', 0, b'i', 0]));
        bytes.extend(matrix_element(MX_DOUBLE | FLAG_COMPLEX, &[1, 1], "z", MI_DOUBLE, &[0; 8]));
        let file = MatFile::parse(Path::new("c.mat"), &bytes).unwrap();
        assert_eq!(file.get("u8s").unwrap().data, MatData::F64(vec![1.0, 2.0, 250.0]));
        assert_eq!(file.get("i16s").unwrap().data, MatData::F32(vec![-3.0, 7.0]));
        assert!(file.get("chars").unwrap_err().to_string().contains("character variables are not supported"));
        assert!(file.get("z").unwrap_err().to_string().contains("complex"));
    }

    #[test]
    fn compressed_elements_are_inflated() {
        let vars = sample_vars();
        let plain = to_bytes(&vars);
        let first_end = to_bytes(&vars[..1]).len();
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
        z.write_all(&plain[HEADER_LEN..first_end]).unwrap();
        let packed = z.finish().unwrap();
        let mut bytes = plain[..HEADER_LEN].to_vec();
        bytes.extend_from_slice(&MI_COMPRESSED.to_le_bytes());
        bytes.extend_from_slice(&(packed.len() as u32).to_le_bytes());
        bytes.extend_from_slice(&packed);
        bytes.extend_from_slice(&plain[first_end..]);
        assert_eq!(MatFile::parse(Path::new("z.mat"), &bytes).unwrap().vars, vars);
        let checksum = HEADER_LEN + 8 + packed.len() - 1;
        let mut bad = bytes.clone();
        bad[checksum] ^= 0xff;
        assert!(format_err(MatFile::parse(Path::new("z.mat"), &bad)).contains("zlib"));
        for cut in HEADER_LEN + 8..HEADER_LEN + 8 + packed.len() {
            let mut cut_bytes = plain[..HEADER_LEN].to_vec();
            cut_bytes.extend_from_slice(&MI_COMPRESSED.to_le_bytes());
            cut_bytes.extend_from_slice(&((cut - HEADER_LEN - 8) as u32).to_le_bytes());
            cut_bytes.extend_from_slice(&packed[..cut - HEADER_LEN - 8]);
            format_err(MatFile::parse(Path::new("z.mat"), &cut_bytes));
        }
    }
}
