//! Reader for legacy (pre-1.6, non-zip) `torch.save` checkpoints, without Python.
//!
//! The authors published their trained weights as such a file. It is a sequence of pickles
//! (protocol 2; opcodes as documented in CPython's `Lib/pickletools.py`) followed by raw data:
//!
//! 1. the magic number `0x1950a86a20f9469cfc6c`, 2. the protocol version `1001`, 3. a
//!    `sys_info` dict (`little_endian`, type sizes), 4. the saved object itself, 5. the list
//!    of storage keys, and then, for every key in that order, a little-endian `u64` element
//!    count followed by the storage's raw little-endian elements.
//!
//! Inside the saved object a tensor is the call
//! `torch._utils._rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad,
//! backward_hooks)`, where `storage` comes from a persistent id (`BINPERSID`) of the form
//! `('storage', torch.FloatStorage, key, location, numel, None)`.
//!
//! This module runs those pickles on a small pickle machine of its own: a value enum whose
//! containers live in an arena (so that memoised objects are shared as in Python, and deep
//! nesting cannot overflow the stack on drop), with only the opcodes that legacy torch files
//! use. Calls of unknown globals become opaque objects; only `OrderedDict` and the tensor
//! rebuild functions are interpreted. Every length is checked against the bytes that remain
//! before anything is allocated, so a malformed or truncated file gives [`Error::Format`] —
//! never a panic, a hang or an allocation larger than the file.

use crate::error::{Error, Result};
use crate::tensor::Tensor;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::Path;
use std::rc::Rc;

const MAGIC: i128 = 0x1950a86a20f9469cfc6c;
const PROTOCOL_VERSION: i128 = 1001;
/// PyTorch's limit on tensor dimensions; also keeps each rebuild call cheap.
const MAX_DIMS: usize = 64;
/// Storage classes and their element sizes in bytes.
const STORAGE_TYPES: [(&str, usize); 10] = [
    ("DoubleStorage", 8),
    ("FloatStorage", 4),
    ("HalfStorage", 2),
    ("BFloat16Storage", 2),
    ("LongStorage", 8),
    ("IntStorage", 4),
    ("ShortStorage", 2),
    ("CharStorage", 1),
    ("ByteStorage", 1),
    ("BoolStorage", 1),
];

/// What a legacy checkpoint of the authors' training script holds.
#[derive(Clone, Debug)]
pub struct TorchCheckpoint {
    /// The `net_state` tensors in file order, contiguous row-major, shape = torch size.
    pub tensors: Vec<(String, Tensor<f32>)>,
    /// The top-level int and float entries (`step`, `nll_cma`, `test_nll`, `discount`).
    pub scalars: BTreeMap<String, f64>,
}

/// Reads a legacy `torch.save` checkpoint.
pub fn read_torch_legacy(path: &Path) -> Result<TorchCheckpoint> {
    parse_torch_legacy(path, &crate::io::read(path)?)
}

/// Parses the bytes of a legacy `torch.save` checkpoint; `path` is only used in error messages.
pub fn parse_torch_legacy(path: &Path, bytes: &[u8]) -> Result<TorchCheckpoint> {
    if bytes.starts_with(b"PK\x03\x04") {
        return Err(fail(
            path,
            0,
            "this is a zip-format checkpoint (the default of PyTorch >= 1.6), which this reader \
             does not support; re-save it in the legacy format with \
             `torch.save(obj, path, _use_new_zipfile_serialization=False)`",
        ));
    }
    if bytes.first() != Some(&0x80) {
        return Err(fail(path, 0, "not a legacy PyTorch checkpoint: it does not start with a pickle"));
    }
    let mut vm = Unpickler { path, bytes, heap: Vec::new(), storages: HashMap::new() };
    let (magic, pos) = vm.load(0)?;
    if !matches!(magic, Value::Int(MAGIC)) {
        return Err(fail(path, 0, "not a legacy PyTorch checkpoint: the first pickle is not torch's magic number"));
    }
    let (version, sys_pos) = vm.load(pos)?;
    if !matches!(version, Value::Int(PROTOCOL_VERSION)) {
        return Err(fail(
            path,
            pos,
            format!("unsupported torch serialization protocol ({}, expected 1001)", vm.describe(&version)),
        ));
    }
    let (sys_info, main_pos) = vm.load(sys_pos)?;
    if matches!(vm.get(&sys_info, "little_endian"), Some(Value::Bool(false))) {
        return Err(fail(path, sys_pos, "big-endian checkpoints are not supported"));
    }
    let (main, keys_pos) = vm.load(main_pos)?;
    let (keys, data_pos) = vm.load(keys_pos)?;
    let storages = vm.storage_section(&keys, keys_pos, data_pos)?;

    let Some(entries) = vm.dict(&main) else {
        return Err(fail(path, main_pos, format!("the checkpoint is {}, expected a dict", vm.describe(&main))));
    };
    let mut scalars = BTreeMap::new();
    for (k, v) in entries {
        match (k, v) {
            (Value::Str(k), Value::Int(i)) => scalars.insert(k.to_string(), *i as f64),
            (Value::Str(k), Value::Float(x)) => scalars.insert(k.to_string(), *x),
            _ => None,
        };
    }
    let net_err = |detail: String| Error::format(path, "net_state", detail);
    let net_state =
        vm.get(&main, "net_state").ok_or_else(|| net_err("the checkpoint has no `net_state` entry".into()))?;
    let net_entries =
        vm.dict(net_state).ok_or_else(|| net_err(format!("is {}, expected a dict", vm.describe(net_state))))?;
    let mut tensors = Vec::with_capacity(net_entries.len());
    let mut seen = HashSet::new();
    let mut budget = bytes.len(); // at most one element per file byte, over all tensors
    for (k, v) in net_entries {
        let Value::Str(name) = k else {
            return Err(net_err(format!("has a key that is {}, not a string", vm.describe(k))));
        };
        let Value::Tensor(t) = v else {
            return Err(Error::format(path, format!("tensor `{name}`"), format!("is {}", vm.describe(v))));
        };
        if !seen.insert(name.clone()) {
            return Err(Error::format(path, format!("tensor `{name}`"), "appears twice in net_state"));
        }
        let tensor = materialize(path, bytes, name, t, &storages, &mut budget)?;
        tensors.push((name.to_string(), tensor));
    }
    Ok(TorchCheckpoint { tensors, scalars })
}

/// A pickled value. Containers are indices into the unpickler's arena.
#[derive(Clone)]
enum Value {
    None,
    Bool(bool),
    Int(i128),
    Float(f64),
    Str(Rc<str>),
    /// `module.name` of a `GLOBAL`.
    Global(Rc<str>),
    Tuple(usize),
    List(usize),
    Dict(usize),
    /// A storage, by key.
    Storage(Rc<str>),
    Tensor(Rc<TensorRef>),
    /// The opaque result of calling the named global.
    Object(Rc<str>),
}

/// An arena slot: the items of a tuple or list, or the entries of a dict in insertion order.
enum Node {
    Seq(Vec<Value>),
    Map(Vec<(Value, Value)>),
}

/// The arguments of a tensor rebuild call.
struct TensorRef {
    key: Rc<str>,
    offset: usize,
    size: Vec<usize>,
    stride: Vec<usize>,
}

/// A storage's type as named by its persistent id, and its declared element count.
struct StorageDecl {
    kind: &'static str,
    elem_size: usize,
    numel: u64,
}

/// Where a storage's elements sit in the file.
struct StorageData {
    kind: &'static str,
    elem_size: usize,
    start: usize,
    numel: usize,
}

struct Unpickler<'a> {
    path: &'a Path,
    bytes: &'a [u8],
    heap: Vec<Node>,
    storages: HashMap<Rc<str>, StorageDecl>,
}

/// The pickle machine's stack with its marks (the positions `MARK` recorded).
#[derive(Default)]
struct Stack {
    values: Vec<Value>,
    marks: Vec<usize>,
}

impl Stack {
    fn floor(&self) -> usize {
        self.marks.last().copied().unwrap_or(0)
    }

    fn pop(&mut self) -> Option<Value> {
        (self.values.len() > self.floor()).then(|| self.values.pop()).flatten()
    }

    fn top(&self) -> Option<&Value> {
        self.values.get(self.floor()..)?.last()
    }

    /// The values above the last mark, removing them and the mark.
    fn pop_mark(&mut self) -> Option<Vec<Value>> {
        let mark = self.marks.pop()?;
        Some(self.values.split_off(mark))
    }

    /// The top `n` values above the mark.
    fn pop_n(&mut self, n: usize) -> Option<Vec<Value>> {
        let at = self.values.len().checked_sub(n).filter(|&at| at >= self.floor())?;
        Some(self.values.split_off(at))
    }
}

/// Reads `n` bytes at `*pos`, advancing it.
fn take<'b>(bytes: &'b [u8], pos: &mut usize, n: usize) -> Option<&'b [u8]> {
    let s = bytes.get(*pos..pos.checked_add(n)?)?;
    *pos += n;
    Some(s)
}

fn take_array<const N: usize>(bytes: &[u8], pos: &mut usize) -> Option<[u8; N]> {
    let mut a = [0u8; N];
    a.copy_from_slice(take(bytes, pos, N)?);
    Some(a)
}

/// A format error at a byte offset.
fn fail(path: &Path, pos: usize, detail: impl Into<String>) -> Error {
    Error::format(path, format!("byte offset {pos}"), detail)
}

impl Unpickler<'_> {
    fn err(&self, pos: usize, detail: impl Into<String>) -> Error {
        fail(self.path, pos, detail)
    }

    fn alloc(&mut self, node: Node) -> usize {
        self.heap.push(node);
        self.heap.len() - 1
    }

    /// Runs the pickle starting at `start`; returns its value and the offset after `STOP`.
    fn load(&mut self, start: usize) -> Result<(Value, usize)> {
        let (path, bytes) = (self.path, self.bytes);
        let mut st = Stack::default();
        let mut memo: HashMap<u32, Value> = HashMap::new();
        let mut pos = start;
        loop {
            let op_pos = pos;
            let Some(&op) = bytes.get(pos) else {
                return Err(self.err(pos, "the pickle ends without STOP (truncated file?)"));
            };
            pos += 1;
            let truncated = || fail(path, op_pos, format!("the file ends inside opcode {:?}", op as char));
            let underflow = || fail(path, op_pos, format!("opcode {:?} finds too few values on the stack", op as char));
            macro_rules! arg {
                ($n:literal) => {
                    take_array::<$n>(bytes, &mut pos).ok_or_else(truncated)?
                };
            }
            macro_rules! text {
                ($len:expr) => {{
                    let len =
                        usize::try_from(i64::from($len)).map_err(|_| self.err(op_pos, "negative string length"))?;
                    let raw = take(bytes, &mut pos, len).ok_or_else(truncated)?;
                    let s = std::str::from_utf8(raw).map_err(|_| self.err(op_pos, "string is not UTF-8"))?;
                    Value::Str(s.into())
                }};
            }
            let value = match op {
                0x80 => {
                    if arg!(1)[0] > 5 {
                        return Err(self.err(op_pos, "unknown pickle protocol"));
                    }
                    continue;
                }
                0x95 => {
                    arg!(8); // FRAME: the frame length is only a hint
                    continue;
                }
                b'.' => return Ok((st.pop().ok_or_else(underflow)?, pos)),
                b'(' => {
                    st.marks.push(st.values.len());
                    continue;
                }
                b'}' => Value::Dict(self.alloc(Node::Map(Vec::new()))),
                b']' => Value::List(self.alloc(Node::Seq(Vec::new()))),
                b')' => Value::Tuple(self.alloc(Node::Seq(Vec::new()))),
                b't' => {
                    let items = st.pop_mark().ok_or_else(underflow)?;
                    Value::Tuple(self.alloc(Node::Seq(items)))
                }
                0x85..=0x87 => {
                    let items = st.pop_n(usize::from(op - 0x84)).ok_or_else(underflow)?;
                    Value::Tuple(self.alloc(Node::Seq(items)))
                }
                b'J' => Value::Int(i32::from_le_bytes(arg!(4)).into()),
                b'K' => Value::Int(arg!(1)[0].into()),
                b'M' => Value::Int(u16::from_le_bytes(arg!(2)).into()),
                0x8a => {
                    let n = usize::from(arg!(1)[0]);
                    let raw = take(bytes, &mut pos, n).ok_or_else(truncated)?;
                    if n > 16 {
                        return Err(self.err(op_pos, format!("{n}-byte integer is too large")));
                    }
                    let fill = if raw.last().is_some_and(|&b| b >= 0x80) { 0xff } else { 0 };
                    let mut le = [fill; 16];
                    le[..n].copy_from_slice(raw);
                    Value::Int(i128::from_le_bytes(le))
                }
                b'G' => Value::Float(f64::from_be_bytes(arg!(8))),
                b'X' => text!(u32::from_le_bytes(arg!(4))),
                0x8c | b'U' => text!(arg!(1)[0]),
                b'T' => text!(i32::from_le_bytes(arg!(4))),
                b'N' => Value::None,
                0x88 => Value::Bool(true),
                0x89 => Value::Bool(false),
                b'c' => {
                    let mut line = || -> Option<&str> {
                        let len = bytes.get(pos..)?.iter().position(|&b| b == b'\n')?;
                        let s = std::str::from_utf8(take(bytes, &mut pos, len)?).ok()?;
                        pos += 1;
                        Some(s)
                    };
                    let (module, name) = (line(), line());
                    let (Some(module), Some(name)) = (module, name) else {
                        return Err(self.err(op_pos, "GLOBAL needs two newline-terminated UTF-8 lines"));
                    };
                    Value::Global(format!("{module}.{name}").into())
                }
                0x93 => match (st.pop(), st.pop()) {
                    (Some(Value::Str(name)), Some(Value::Str(module))) => {
                        Value::Global(format!("{module}.{name}").into())
                    }
                    _ => return Err(self.err(op_pos, "STACK_GLOBAL needs two strings")),
                },
                b'R' | 0x81 => {
                    let args = st.pop().ok_or_else(underflow)?;
                    let func = st.pop().ok_or_else(underflow)?;
                    self.call(op_pos, func, args)?
                }
                b'b' => {
                    // BUILD sets an object's state, which nothing here reads.
                    st.pop().ok_or_else(underflow)?;
                    st.top().ok_or_else(underflow)?;
                    continue;
                }
                b'Q' => {
                    let pid = st.pop().ok_or_else(underflow)?;
                    self.persistent_load(op_pos, &pid)?
                }
                b'q' | b'r' | 0x94 => {
                    let key = match op {
                        b'q' => u32::from(arg!(1)[0]),
                        b'r' => u32::from_le_bytes(arg!(4)),
                        _ => u32::try_from(memo.len()).map_err(|_| self.err(op_pos, "memo is full"))?,
                    };
                    memo.insert(key, st.top().ok_or_else(underflow)?.clone());
                    continue;
                }
                b'h' | b'j' => {
                    let key = if op == b'h' { u32::from(arg!(1)[0]) } else { u32::from_le_bytes(arg!(4)) };
                    memo.get(&key).cloned().ok_or_else(|| self.err(op_pos, format!("memo has no entry {key}")))?
                }
                b's' | b'u' | b'a' | b'e' => {
                    let items = match op {
                        b's' => st.pop_n(2),
                        b'a' => st.pop_n(1),
                        _ => st.pop_mark(),
                    };
                    let items = items.ok_or_else(underflow)?;
                    let target = st.top().ok_or_else(underflow)?.clone();
                    self.add_items(op_pos, &target, items, matches!(op, b's' | b'u'))?;
                    continue;
                }
                b'd' => {
                    let items = st.pop_mark().ok_or_else(underflow)?;
                    let id = self.alloc(Node::Map(Vec::new()));
                    self.add_items(op_pos, &Value::Dict(id), items, true)?;
                    Value::Dict(id)
                }
                b'l' => {
                    let items = st.pop_mark().ok_or_else(underflow)?;
                    Value::List(self.alloc(Node::Seq(items)))
                }
                _ => return Err(self.err(op_pos, format!("unsupported pickle opcode {op:#04x}"))),
            };
            st.values.push(value);
        }
    }

    /// `SETITEM(S)` (`pairs`) or `APPEND(S)` on `target`; items given to opaque objects are dropped.
    fn add_items(&mut self, pos: usize, target: &Value, items: Vec<Value>, pairs: bool) -> Result<()> {
        match target {
            Value::Object(_) => Ok(()),
            Value::Dict(id) if pairs => {
                if !items.len().is_multiple_of(2) {
                    return Err(self.err(pos, "SETITEMS with an odd number of values"));
                }
                if let Some(Node::Map(map)) = self.heap.get_mut(*id) {
                    let mut it = items.into_iter();
                    while let (Some(k), Some(v)) = (it.next(), it.next()) {
                        map.push((k, v));
                    }
                }
                Ok(())
            }
            Value::List(id) if !pairs => {
                if let Some(Node::Seq(list)) = self.heap.get_mut(*id) {
                    list.extend(items);
                }
                Ok(())
            }
            _ => Err(self.err(pos, format!("cannot add items to {}", self.describe(target)))),
        }
    }

    /// `REDUCE` / `NEWOBJ`: interprets the few calls whose results are needed.
    fn call(&mut self, pos: usize, func: Value, args: Value) -> Result<Value> {
        let Value::Global(name) = func else {
            return Err(self.err(pos, format!("call of {}, expected a global", self.describe(&func))));
        };
        let Some(args) = self.seq(&args) else {
            return Err(self.err(pos, format!("{name} is called with {}", self.describe(&args))));
        };
        if &*name == "collections.OrderedDict" && args.is_empty() {
            return Ok(Value::Dict(self.alloc(Node::Map(Vec::new()))));
        }
        Ok(match &*name {
            "torch._utils._rebuild_tensor_v2" | "torch._utils._rebuild_tensor" => {
                let bad = |detail: &str| self.err(pos, format!("{name}: {detail}"));
                let [Value::Storage(key), Value::Int(offset), size, stride, ..] = args else {
                    return Err(bad("expected (storage, offset, size, stride, ...)"));
                };
                let (Ok(offset), Some(size), Some(stride)) =
                    (usize::try_from(*offset), self.usizes(size), self.usizes(stride))
                else {
                    return Err(bad("offset, size and stride must be non-negative ints, at most 64 of them"));
                };
                if size.len() != stride.len() {
                    return Err(bad("size and stride differ in length"));
                }
                let key = key.clone();
                Value::Tensor(Rc::new(TensorRef { key, offset, size, stride }))
            }
            "torch._utils._rebuild_parameter" => match args.first() {
                Some(t @ Value::Tensor(_)) => t.clone(),
                _ => return Err(self.err(pos, "_rebuild_parameter of something other than a tensor")),
            },
            _ => Value::Object(name),
        })
    }

    /// `BINPERSID`: a storage reference `('storage', type, key, location, numel, view)`.
    fn persistent_load(&mut self, pos: usize, pid: &Value) -> Result<Value> {
        let Some([Value::Str(tag), Value::Global(ty), Value::Str(key), Value::Str(_), Value::Int(numel), view]) =
            self.seq(pid)
        else {
            return Err(self.err(pos, "persistent id is not ('storage', type, key, location, size, view)"));
        };
        if &**tag != "storage" {
            return Err(self.err(pos, format!("unsupported persistent id kind {tag:?}")));
        }
        if !matches!(view, Value::None) {
            return Err(self.err(pos, format!("storage {key} is a view of another storage; views are not supported")));
        }
        let short = ty.strip_prefix("torch.cuda.").or_else(|| ty.strip_prefix("torch."));
        let Some(&(kind, elem_size)) = STORAGE_TYPES.iter().find(|(n, _)| Some(*n) == short) else {
            return Err(self.err(pos, format!("unknown storage type {ty}")));
        };
        let numel = u64::try_from(*numel).map_err(|_| self.err(pos, "negative storage size"))?;
        let key = key.clone();
        match self.storages.get(&key) {
            Some(old) if old.kind != kind || old.numel != numel => {
                Err(self.err(pos, format!("storage {key} is declared twice with different types or sizes")))
            }
            Some(_) => Ok(Value::Storage(key)),
            None => {
                self.storages.insert(key.clone(), StorageDecl { kind, elem_size, numel });
                Ok(Value::Storage(key))
            }
        }
    }

    /// Locates every storage listed in `keys` (the pickle at `keys_pos`) in the data from `pos`.
    fn storage_section(&self, keys: &Value, keys_pos: usize, mut pos: usize) -> Result<HashMap<Rc<str>, StorageData>> {
        if !matches!(keys, Value::List(_)) {
            return Err(self.err(keys_pos, format!("the storage key list is {}", self.describe(keys))));
        }
        let mut out = HashMap::new();
        for key in self.seq(keys).unwrap_or(&[]) {
            let Value::Str(key) = key else {
                return Err(self.err(keys_pos, format!("a storage key is {}", self.describe(key))));
            };
            let Some(decl) = self.storages.get(key) else {
                return Err(self.err(keys_pos, format!("storage {key} is listed but no tensor refers to it")));
            };
            let Some(count) = take_array::<8>(self.bytes, &mut pos).map(u64::from_le_bytes) else {
                return Err(self.err(pos, format!("the file ends before the element count of storage {key}")));
            };
            if count != decl.numel {
                return Err(
                    self.err(pos - 8, format!("storage {key} holds {count} elements, its pickle says {}", decl.numel))
                );
            }
            let remaining = self.bytes.len() - pos;
            let len = count.checked_mul(decl.elem_size as u64).and_then(|n| usize::try_from(n).ok());
            let Some(len) = len.filter(|&n| n <= remaining) else {
                return Err(
                    self.err(pos, format!("storage {key} needs {count} elements, only {remaining} bytes remain"))
                );
            };
            let data =
                StorageData { kind: decl.kind, elem_size: decl.elem_size, start: pos, numel: len / decl.elem_size };
            if out.insert(key.clone(), data).is_some() {
                return Err(self.err(keys_pos, format!("storage {key} is listed twice")));
            }
            pos += len;
        }
        if pos != self.bytes.len() {
            return Err(self.err(pos, format!("{} unexpected bytes after the last storage", self.bytes.len() - pos)));
        }
        Ok(out)
    }

    /// The items of a tuple or list.
    fn seq(&self, v: &Value) -> Option<&[Value]> {
        let (Value::Tuple(id) | Value::List(id)) = v else {
            return None;
        };
        match self.heap.get(*id)? {
            Node::Seq(items) => Some(items),
            Node::Map(_) => None,
        }
    }

    /// The entries of a dict.
    fn dict(&self, v: &Value) -> Option<&[(Value, Value)]> {
        match v {
            Value::Dict(id) => match self.heap.get(*id)? {
                Node::Map(entries) => Some(entries),
                Node::Seq(_) => None,
            },
            _ => None,
        }
    }

    /// The value of string key `key` in dict `v` (the last one set, as in Python).
    fn get(&self, v: &Value, key: &str) -> Option<&Value> {
        self.dict(v)?.iter().rev().find(|(k, _)| matches!(k, Value::Str(s) if &**s == key)).map(|(_, v)| v)
    }

    /// A tuple of at most [`MAX_DIMS`] non-negative ints.
    fn usizes(&self, v: &Value) -> Option<Vec<usize>> {
        let items = self.seq(v).filter(|items| items.len() <= MAX_DIMS)?;
        items
            .iter()
            .map(|x| match x {
                Value::Int(i) => usize::try_from(*i).ok(),
                _ => None,
            })
            .collect()
    }

    /// A short description of a value for error messages.
    fn describe(&self, v: &Value) -> String {
        match v {
            Value::None => "None".into(),
            Value::Bool(b) => format!("the bool {b}"),
            Value::Int(i) => format!("the int {i}"),
            Value::Float(x) => format!("the float {x}"),
            Value::Str(s) => format!("the string {s:?}"),
            Value::Global(g) => format!("the global {g}"),
            Value::Tuple(_) => "a tuple".into(),
            Value::List(_) => "a list".into(),
            Value::Dict(_) => "a dict".into(),
            Value::Storage(k) => format!("storage {k}"),
            Value::Tensor(_) => "a tensor".into(),
            Value::Object(name) => format!("an object made by {name}"),
        }
    }
}

/// Copies a tensor out of its storage into contiguous row-major `f32`, spending its element
/// count from `budget`.
fn materialize(
    path: &Path,
    bytes: &[u8],
    name: &str,
    t: &TensorRef,
    storages: &HashMap<Rc<str>, StorageData>,
    budget: &mut usize,
) -> Result<Tensor<f32>> {
    let fail = |detail: String| Error::format(path, format!("tensor `{name}`"), detail);
    let s = storages.get(&t.key).ok_or_else(|| fail(format!("its storage {} is not in the file", t.key)))?;
    let numel = t.size.iter().try_fold(1usize, |a, &d| a.checked_mul(d));
    let numel = numel.filter(|&n| n <= *budget).ok_or_else(|| {
        fail(format!("size {:?} holds more elements than the file could (overlapping views?)", t.size))
    })?;
    *budget -= numel;
    if numel > 0 {
        let last =
            t.size.iter().zip(&t.stride).try_fold(t.offset, |acc, (&n, &st)| acc.checked_add((n - 1).checked_mul(st)?));
        if last.is_none_or(|l| l >= s.numel) {
            return Err(fail(format!(
                "size {:?}, stride {:?} and offset {} run past its storage of {} elements",
                t.size, t.stride, t.offset, s.numel
            )));
        }
    }
    let read: fn(&[u8]) -> f32 = match s.kind {
        "FloatStorage" => |b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]),
        "DoubleStorage" => |b| f64::from_le_bytes([b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]]) as f32,
        other => return Err(fail(format!("{other} tensors are not supported (only FloatStorage and DoubleStorage)"))),
    };
    // Every index below is at most `last`, which was checked to lie inside the storage.
    let raw = &bytes[s.start..s.start + s.numel * s.elem_size];
    let mut data = Vec::with_capacity(numel);
    let mut idx = vec![0usize; t.size.len()];
    let mut offset = t.offset;
    for _ in 0..numel {
        data.push(read(&raw[offset * s.elem_size..]));
        // Wrapping steps: a stride past the end is taken only by a dimension that then wraps.
        for k in (0..idx.len()).rev() {
            idx[k] += 1;
            offset = offset.wrapping_add(t.stride[k]);
            if idx[k] < t.size[k] {
                break;
            }
            offset = offset.wrapping_sub(t.stride[k].wrapping_mul(t.size[k]));
            idx[k] = 0;
        }
    }
    Tensor::from_vec(&t.size, data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// A file of the authors' published example data, or `None` (said loudly) when absent.
    fn reference_file(name: &str) -> Option<PathBuf> {
        crate::io::reference_dir_for_test(name).map(|d| d.join("upstream-example").join(name))
    }

    fn format_err(result: Result<TorchCheckpoint>) -> String {
        match result {
            Err(e @ Error::Format { .. }) => e.to_string(),
            Err(e) => panic!("expected a format error, got {e}"),
            Ok(c) => panic!("expected a format error, got {} tensors", c.tensors.len()),
        }
    }

    /// `BINUNICODE` of `s`.
    fn text(s: &str) -> Vec<u8> {
        [&[b'X'][..], &(s.len() as u32).to_le_bytes(), s.as_bytes()].concat()
    }

    /// `MARK BININT1... TUPLE`.
    fn small_tuple(items: &[u8]) -> Vec<u8> {
        let mut b = vec![b'('];
        items.iter().for_each(|&x| b.extend([b'K', x]));
        b.push(b't');
        b
    }

    /// A legacy checkpoint written opcode by opcode: `{'step': 7, 'test_nll': 0.5, 'net_state':
    /// OrderedDict(w=tensor)}` with one storage `"0"` of `numel` elements of type `storage`.
    fn synthetic(storage: &str, numel: u8, offset: u8, size: &[u8], stride: &[u8], data: &[u8]) -> Vec<u8> {
        let mut b = vec![0x80, 2, 0x8a, 10];
        b.extend_from_slice(&MAGIC.to_le_bytes()[..10]);
        b.extend_from_slice(b".\x80\x02M\xe9\x03.\x80\x02}(");
        b.extend(text("little_endian"));
        b.extend_from_slice(b"\x88u.\x80\x02}(");
        b.extend(text("step"));
        b.extend_from_slice(b"K\x07");
        b.extend(text("test_nll"));
        b.push(b'G');
        b.extend_from_slice(&0.5f64.to_be_bytes());
        b.extend(text("net_state"));
        b.extend_from_slice(b"ccollections\nOrderedDict\n)R(");
        b.extend(text("w"));
        b.extend_from_slice(b"ctorch._utils\n_rebuild_tensor_v2\n((");
        b.extend(text("storage"));
        b.extend_from_slice(format!("ctorch\n{storage}\n").as_bytes());
        b.extend(text("0"));
        b.extend(text("cpu"));
        b.extend_from_slice(&[b'K', numel, b'N', b't', b'Q', b'K', offset]);
        b.extend(small_tuple(size));
        b.extend(small_tuple(stride));
        b.extend_from_slice(b"\x89NtRuu.\x80\x02](");
        b.extend(text("0"));
        b.extend_from_slice(b"e.");
        b.extend_from_slice(&u64::from(numel).to_le_bytes());
        b.extend_from_slice(data);
        b
    }

    fn f32_bytes(n: u8) -> Vec<u8> {
        (0..n).flat_map(|k| f32::from(k).to_le_bytes()).collect()
    }

    #[test]
    fn reads_the_authors_weights() {
        let Some(path) = reference_file("example_weights6.34.pth") else {
            return;
        };
        let ckpt = read_torch_legacy(&path).unwrap();
        let expected: [(&str, &[usize]); 16] = [
            ("feat_block.1.weight", &[64, 5, 3, 3]),
            ("feat_block.1.bias", &[64]),
            ("feat_block.4.weight", &[64, 64, 3, 3]),
            ("feat_block.4.bias", &[64]),
            ("feat_block.7.weight", &[64, 64, 3, 3]),
            ("feat_block.7.bias", &[64]),
            ("feat_block.10.weight", &[25, 64, 3, 3]),
            ("feat_block.10.bias", &[25]),
            ("regression_block.0.weight", &[64, 30, 1, 1]),
            ("regression_block.0.bias", &[64]),
            ("regression_block.2.weight", &[64, 64, 1, 1]),
            ("regression_block.2.bias", &[64]),
            ("regression_block.4.weight", &[64, 64, 1, 1]),
            ("regression_block.4.bias", &[64]),
            ("regression_block.6.weight", &[1, 64, 1, 1]),
            ("regression_block.6.bias", &[1]),
        ];
        let got: Vec<(&str, &[usize])> = ckpt.tensors.iter().map(|(n, t)| (n.as_str(), t.shape())).collect();
        assert_eq!(got, expected);
        assert!(ckpt.tensors.iter().all(|(_, t)| t.first_non_finite().is_none()));
        // First elements and sums, as decoded independently with Python's pickle and numpy.
        let t = |name: &str| &ckpt.tensors.iter().find(|(n, _)| n == name).unwrap().1;
        assert_eq!(t("feat_block.1.weight").data()[0].to_bits(), 0x3edfbf23);
        assert_eq!(t("regression_block.6.bias").data()[0].to_bits(), 0x3d2c7418);
        let sum = |name: &str| t(name).data().iter().map(|&x| f64::from(x)).sum::<f64>();
        assert!((sum("feat_block.4.weight") + 185.348406).abs() < 1e-4);
        assert!((sum("regression_block.0.weight") - 4.735949).abs() < 1e-5);
        let keys: Vec<&str> = ckpt.scalars.keys().map(String::as_str).collect();
        assert_eq!(keys, ["discount", "nll_cma", "step", "test_nll"]);
        assert_eq!(ckpt.scalars["step"], 940.0);
        assert_eq!(ckpt.scalars["test_nll"], 0.720122159457321);
        assert_eq!(ckpt.scalars["nll_cma"], 0.6281473760000864);
        assert_eq!(ckpt.scalars["discount"], 0.9);
    }

    #[test]
    fn offsets_and_strides_are_gathered_into_row_major_order() {
        // element [i, j] = storage[3 + i + 2 j]
        let bytes = synthetic("FloatStorage", 10, 3, &[2, 3], &[1, 2], &f32_bytes(10));
        let ckpt = parse_torch_legacy(Path::new("s.pth"), &bytes).unwrap();
        assert_eq!(ckpt.tensors.len(), 1);
        let (name, w) = &ckpt.tensors[0];
        assert_eq!((name.as_str(), w.shape()), ("w", &[2, 3][..]));
        assert_eq!(w.data(), [3.0, 5.0, 7.0, 4.0, 6.0, 8.0]);
        assert_eq!(ckpt.scalars, BTreeMap::from([("step".into(), 7.0), ("test_nll".into(), 0.5)]));
        let doubles: Vec<u8> = (0..10).flat_map(|k| f64::from(k).to_le_bytes()).collect();
        let bytes = synthetic("DoubleStorage", 10, 0, &[5], &[2], &doubles);
        let ckpt = parse_torch_legacy(Path::new("d.pth"), &bytes).unwrap();
        assert_eq!(ckpt.tensors[0].1.data(), [0.0, 2.0, 4.0, 6.0, 8.0]);
    }

    #[test]
    fn bad_tensors_are_reported_by_name() {
        let past_end = synthetic("FloatStorage", 10, 5, &[2, 3], &[1, 2], &f32_bytes(10));
        let msg = format_err(parse_torch_legacy(Path::new("s.pth"), &past_end));
        assert!(msg.contains("tensor `w`") && msg.contains("run past its storage of 10"), "{msg}");
        let longs: Vec<u8> = (0..4u64).flat_map(|k| k.to_le_bytes()).collect();
        let msg =
            format_err(parse_torch_legacy(Path::new("l.pth"), &synthetic("LongStorage", 4, 0, &[4], &[1], &longs)));
        assert!(msg.contains("tensor `w`") && msg.contains("LongStorage"), "{msg}");
        let mut short = synthetic("FloatStorage", 10, 0, &[10], &[1], &f32_bytes(10));
        short.truncate(short.len() - 4);
        let msg = format_err(parse_torch_legacy(Path::new("t.pth"), &short));
        assert!(msg.contains("storage 0 needs 10 elements"), "{msg}");
    }

    #[test]
    fn every_truncation_is_an_error() {
        let bytes = synthetic("FloatStorage", 10, 3, &[2, 3], &[1, 2], &f32_bytes(10));
        for cut in 0..bytes.len() {
            format_err(parse_torch_legacy(Path::new("s.pth"), &bytes[..cut]));
        }
        let Some(path) = reference_file("example_weights6.34.pth") else {
            return;
        };
        let real = std::fs::read(&path).unwrap();
        let boundaries = [5747, 5748, 6763, 6764, 6771, 6772, real.len() - 1];
        for cut in (0..real.len()).step_by(997).chain(boundaries) {
            let msg = format_err(parse_torch_legacy(&path, &real[..cut]));
            assert!(msg.contains("example_weights6.34.pth: byte offset"), "{msg}");
        }
    }

    #[test]
    fn non_checkpoints_are_rejected_clearly() {
        let p = Path::new("x.pth");
        let zip = [&b"PK\x03\x04"[..], &[0; 60]].concat();
        let msg = format_err(parse_torch_legacy(p, &zip));
        assert!(msg.contains("zip") && msg.contains("_use_new_zipfile_serialization=False"), "{msg}");
        let mat = crate::data::mat::to_bytes(&[crate::data::mat::MatVar::f32("a", &[1, 1], vec![1.0])]);
        assert!(format_err(parse_torch_legacy(p, &mat)).contains("does not start with a pickle"));
        assert!(format_err(parse_torch_legacy(p, b"\x80\x02K\x01.")).contains("magic"));
        // a huge string length in a tiny file
        assert!(format_err(parse_torch_legacy(p, b"\x80\x02X\xff\xff\xff\xff")).contains("ends inside"));
        // deep nesting must not overflow the stack (the first pickle is then not the magic)
        let mut deep = vec![0x80, 2];
        deep.extend(std::iter::repeat_n(b']', 200_000));
        deep.extend(std::iter::repeat_n(b'a', 199_999));
        deep.push(b'.');
        assert!(format_err(parse_torch_legacy(p, &deep)).contains("magic"));
        // pseudo-random bytes, with and without a leading PROTO opcode
        let mut state = 0x2545f4914f6cdd1du64;
        for trial in 0..200 {
            let mut noise: Vec<u8> = (0..1 + trial * 7)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    state as u8
                })
                .collect();
            if trial % 2 == 0 {
                noise.splice(0..0, [0x80, 2]);
            }
            format_err(parse_torch_legacy(p, &noise));
        }
    }
}
