//! The Python values inside the datasets' `.npy` files: NumPy object arrays, whose payload is
//! a pickle of the array (`np.save(..., allow_pickle=True)`), holding dicts, lists, floats,
//! strings, NumPy arrays and NumPy scalars.
//!
//! The header is read and written by `npyz`. The pickle is read here, not by `serde-pickle`:
//! that crate drops what NumPy's reduce calls carry (`_reconstruct`, `dtype`, `scalar`), so
//! an array's element type and every NumPy scalar (DexGraspBench's `obj_scale`) would be lost.
//! The reader is a pickle machine for protocols 2–5 that builds values only, never calls
//! anything: the globals it accepts are NumPy's array, dtype and scalar constructors and
//! `_codecs.encode` (protocol 2's bytes); any other global is an error that names it.

use std::io::Cursor;

use crate::error::{ErrorKind, HoldfastError, Result};

/// A Python value as the datasets store it.
#[derive(Debug, Clone, PartialEq)]
pub enum PyValue {
    /// `None`.
    None,
    /// `bool` (and NumPy `bool_` scalars).
    Bool(bool),
    /// `int` that fits 64 bits (and NumPy integer scalars).
    Int(i64),
    /// `float` (and NumPy floating scalars, widened to f64).
    Float(f64),
    /// `str`.
    Str(String),
    /// `bytes`.
    Bytes(Vec<u8>),
    /// `list`.
    List(Vec<PyValue>),
    /// `tuple`.
    Tuple(Vec<PyValue>),
    /// `dict`, in insertion order.
    Dict(Vec<(PyValue, PyValue)>),
    /// A NumPy array (C order).
    Array(NdArray),
}

/// A NumPy array: its shape and its elements in C (row-major) order.
#[derive(Debug, Clone, PartialEq)]
pub struct NdArray {
    /// Extent of each axis (empty for a 0-d array).
    pub shape: Vec<usize>,
    /// The elements.
    pub elements: Elements,
}

/// The elements of an [`NdArray`].
#[derive(Debug, Clone, PartialEq)]
pub enum Elements {
    /// Numbers of any numeric dtype (`f2`–`f8`, `i1`–`i8`, `u1`–`u8`, `b1`), as f64.
    Numbers(Vec<f64>),
    /// Python objects (dtype `O`).
    Objects(Vec<PyValue>),
}

impl PyValue {
    /// The value of `key` in a dict with string keys.
    pub fn get(&self, key: &str) -> Option<&PyValue> {
        match self {
            PyValue::Dict(items) => items
                .iter()
                .rfind(|(k, _)| matches!(k, PyValue::Str(s) if s == key))
                .map(|(_, v)| v),
            _ => None,
        }
    }

    /// The number this value is: a float, int or bool, or a one-element numeric array.
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            PyValue::Float(v) => Some(*v),
            PyValue::Int(v) => Some(*v as f64),
            PyValue::Bool(v) => Some(f64::from(u8::from(*v))),
            PyValue::Array(NdArray {
                elements: Elements::Numbers(values),
                ..
            }) if values.len() == 1 => Some(values[0]),
            _ => None,
        }
    }

    /// Python's name of this value's type, for error messages.
    pub fn type_name(&self) -> &'static str {
        match self {
            PyValue::None => "None",
            PyValue::Bool(_) => "bool",
            PyValue::Int(_) => "int",
            PyValue::Float(_) => "float",
            PyValue::Str(_) => "str",
            PyValue::Bytes(_) => "bytes",
            PyValue::List(_) => "list",
            PyValue::Tuple(_) => "tuple",
            PyValue::Dict(_) => "dict",
            PyValue::Array(_) => "numpy array",
        }
    }

    /// A float array of `shape` from `values` (C order).
    pub fn float_array(shape: Vec<usize>, values: Vec<f64>) -> Self {
        PyValue::Array(NdArray {
            shape,
            elements: Elements::Numbers(values),
        })
    }

    /// A dict with string keys.
    pub fn dict<'a>(items: impl IntoIterator<Item = (&'a str, PyValue)>) -> Self {
        PyValue::Dict(
            items
                .into_iter()
                .map(|(k, v)| (PyValue::Str(k.to_owned()), v))
                .collect(),
        )
    }
}

/// Most values (counting every element of every container) a file may expand to, memo
/// references included: bounds the memory a hostile pickle can claim with repeated `BINGET`s.
pub const MAX_PICKLE_VALUES: usize = 4_000_000;
/// Deepest nesting of containers a pickle may build.
const MAX_DEPTH: usize = 64;

/// Reads a `.npy` file that holds a NumPy object array (`np.save(..., allow_pickle=True)` of a
/// dict or of a list of dicts): the array, whose elements are the saved objects.
pub fn read_npy_objects(bytes: &[u8]) -> Result<NdArray> {
    check_npy_header(bytes)?;
    let file = npyz::NpyFile::new(Cursor::new(bytes))
        .map_err(|e| parse_error(format!("not a .npy file: {e}")))?;
    let descr = file.dtype().descr();
    if !file.uses_pickled_array() {
        return Err(parse_error(format!(
            "the .npy array has dtype {descr}, not objects (dtype |O, saved with \
             allow_pickle=True): it holds no grasp records"
        )));
    }
    let shape: Vec<u64> = file.shape().to_vec();
    let mut cursor = file.into_inner();
    let start = cursor.position() as usize;
    cursor.set_position(0);
    let payload = &cursor.into_inner()[start..];
    match read_pickle(payload)? {
        PyValue::Array(array) if matches!(array.elements, Elements::Objects(_)) => {
            let expected: Vec<usize> = shape.iter().map(|&d| d as usize).collect();
            if array.shape != expected {
                return Err(parse_error(format!(
                    "the .npy header gives shape {expected:?}, its pickle {:?}",
                    array.shape
                )));
            }
            Ok(array)
        }
        other => Err(parse_error(format!(
            "the .npy payload is a pickled {}, not an object array",
            other.type_name()
        ))),
    }
}

/// Longest `.npy` header read: NumPy's own `max_header_size` default.
const MAX_NPY_HEADER: usize = 10_000;
/// Deepest bracket nesting in a header: the dict, a shape tuple, a structured dtype's list of
/// tuples.
const MAX_NPY_HEADER_DEPTH: usize = 3;

/// Refuses what a `.npy` header never is before `npyz` parses it: over [`MAX_NPY_HEADER`]
/// bytes, or nested deeper than [`MAX_NPY_HEADER_DEPTH`] (its literal parser takes time
/// exponential in the nesting).
fn check_npy_header(bytes: &[u8]) -> Result<()> {
    if bytes.len() < 10 || !bytes.starts_with(b"\x93NUMPY") {
        return Err(parse_error(
            "not a .npy file (no \\x93NUMPY magic)".to_owned(),
        ));
    }
    let (length, start) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes")) as usize,
            12,
        ),
        version => {
            return Err(parse_error(format!(
                ".npy format version {version} is not read"
            )));
        }
    };
    if length > MAX_NPY_HEADER {
        return Err(parse_error(format!(
            "the .npy header is {length} bytes, over {MAX_NPY_HEADER}"
        )));
    }
    let header = &bytes[start..bytes.len().min(start + length)];
    let mut depth = 0usize;
    for &byte in header {
        match byte {
            b'{' | b'[' | b'(' => {
                depth += 1;
                if depth > MAX_NPY_HEADER_DEPTH {
                    return Err(parse_error(format!(
                        "the .npy header nests deeper than {MAX_NPY_HEADER_DEPTH} brackets"
                    )));
                }
            }
            b'}' | b']' | b')' => depth = depth.saturating_sub(1),
            _ => {}
        }
    }
    Ok(())
}

/// Writes `elements` as a `.npy` object array of `shape` (what `np.save(path, obj,
/// allow_pickle=True)` writes for a dict, shape `[]`, or a list of dicts, shape `[n]`).
pub fn write_npy_objects(shape: &[usize], elements: Vec<PyValue>) -> Result<Vec<u8>> {
    let mut bytes = Vec::new();
    let dtype = npyz::DType::new_scalar("|O".parse().expect("|O is a type string"));
    let shape_u64: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    use npyz::WriterBuilder as _;
    npyz::WriteOptions::new_header_only()
        .dtype(dtype)
        .shape(&shape_u64)
        .writer(&mut bytes)
        .write_header_only()
        .map_err(|e| HoldfastError::new(ErrorKind::Io, format!(".npy header: {e}")))?;
    let array = PyValue::Array(NdArray {
        shape: shape.to_vec(),
        elements: Elements::Objects(elements),
    });
    bytes.extend(write_pickle(&array));
    Ok(bytes)
}

/// A value under construction on the machine's stack.
#[derive(Debug, Clone)]
enum Item {
    /// A value and its nesting depth (0 for a scalar), kept so that no container is built
    /// deeper than [`MAX_DEPTH`]: dropping, copying and counting values recurse.
    Value(PyValue, usize),
    /// A tuple holding a global or a dtype: the arguments of NumPy's reduce calls and an
    /// array's state. Never nested.
    Tuple(Vec<Item>),
    Global(Global),
    /// `dtype(descr, ...)` before its byte order arrives by BUILD.
    Dtype {
        descr: String,
        byte_order: char,
    },
    /// `_reconstruct(ndarray, ...)` before its state arrives by BUILD.
    ArrayStub,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Global {
    Reconstruct,
    NdarrayClass,
    DtypeClass,
    Scalar,
    Encode,
}

struct Machine<'a> {
    bytes: &'a [u8],
    position: usize,
    stack: Vec<Item>,
    marks: Vec<usize>,
    memo: std::collections::HashMap<u32, Item>,
    /// Values built or copied so far, against [`MAX_PICKLE_VALUES`].
    budget: usize,
}

/// Reads one pickle (protocols 2–5, the binary opcodes; what NumPy and Python 3 write).
pub fn read_pickle(bytes: &[u8]) -> Result<PyValue> {
    let mut machine = Machine {
        bytes,
        position: 0,
        stack: Vec::new(),
        marks: Vec::new(),
        memo: Default::default(),
        budget: 0,
    };
    machine.run()
}

impl Machine<'_> {
    fn error(&self, message: impl std::fmt::Display) -> HoldfastError {
        parse_error(format!("pickle at byte {}: {message}", self.position))
    }

    fn take(&mut self, count: usize) -> Result<&[u8]> {
        let end = self
            .position
            .checked_add(count)
            .filter(|&end| end <= self.bytes.len())
            .ok_or_else(|| self.error(format!("{count} bytes wanted, the file ends first")))?;
        let slice = &self.bytes[self.position..end];
        self.position = end;
        Ok(slice)
    }

    fn byte(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }

    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(
            self.take(4)?.try_into().expect("4 bytes"),
        ))
    }

    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(
            self.take(8)?.try_into().expect("8 bytes"),
        ))
    }

    fn sized(&mut self, length: u64) -> Result<Vec<u8>> {
        let length = usize::try_from(length).map_err(|_| self.error("length too large"))?;
        Ok(self.take(length)?.to_vec())
    }

    fn line(&mut self) -> Result<String> {
        let rest = &self.bytes[self.position..];
        let end = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| self.error("unterminated line"))?;
        let text =
            String::from_utf8(rest[..end].to_vec()).map_err(|_| self.error("line is not UTF-8"))?;
        self.position += end + 1;
        Ok(text)
    }

    fn string(&mut self, bytes: Vec<u8>) -> Result<PyValue> {
        String::from_utf8(bytes)
            .map(PyValue::Str)
            .map_err(|_| self.error("string is not UTF-8"))
    }

    fn push(&mut self, value: PyValue) -> Result<()> {
        self.push_at(value, 0)
    }

    /// Pushes a value nested `depth` deep.
    fn push_at(&mut self, value: PyValue, depth: usize) -> Result<()> {
        if depth > MAX_DEPTH {
            return Err(self.error(format!("containers nested deeper than {MAX_DEPTH}")));
        }
        self.spend(1)?;
        self.stack.push(Item::Value(value, depth));
        Ok(())
    }

    fn spend(&mut self, count: usize) -> Result<()> {
        self.budget = self.budget.saturating_add(count);
        if self.budget > MAX_PICKLE_VALUES {
            return Err(self.error(format!(
                "the pickle expands to more than {MAX_PICKLE_VALUES} values"
            )));
        }
        Ok(())
    }

    fn pop(&mut self) -> Result<Item> {
        if self.marks.last().is_some_and(|&m| m >= self.stack.len()) {
            return Err(self.error("pop across a mark"));
        }
        self.stack
            .pop()
            .ok_or_else(|| self.error("stack underflow"))
    }

    fn pop_value(&mut self) -> Result<(PyValue, usize)> {
        match self.pop()? {
            Item::Value(value, depth) => Ok((value, depth)),
            other => Err(self.error(format!("expected a value, found {other:?}"))),
        }
    }

    fn pop_mark(&mut self) -> Result<Vec<Item>> {
        let mark = self
            .marks
            .pop()
            .ok_or_else(|| self.error("no mark to pop to"))?;
        Ok(self.stack.split_off(mark))
    }

    /// The values of `items` and the depth of a container holding them.
    fn values(&self, items: Vec<Item>) -> Result<(Vec<PyValue>, usize)> {
        let mut depth = 1;
        let values = items
            .into_iter()
            .map(|item| match item {
                Item::Value(value, d) => {
                    depth = depth.max(d + 1);
                    Ok(value)
                }
                other => Err(self.error(format!("expected a value, found {other:?}"))),
            })
            .collect::<Result<_>>()?;
        Ok((values, depth))
    }

    /// The container on top of the stack, its depth raised to `depth` (that of a container
    /// of the items about to be added).
    fn top_container(&mut self, depth: usize) -> Result<&mut PyValue> {
        if depth > MAX_DEPTH {
            return Err(self.error(format!("containers nested deeper than {MAX_DEPTH}")));
        }
        let position = self.position;
        match self.stack.last_mut() {
            Some(Item::Value(value, top)) => {
                *top = (*top).max(depth);
                Ok(value)
            }
            _ => Err(parse_error(format!(
                "pickle at byte {position}: expected a container on the stack"
            ))),
        }
    }

    fn extend_list(&mut self, items: Vec<PyValue>, depth: usize) -> Result<()> {
        match self.top_container(depth)? {
            PyValue::List(list) => {
                list.extend(items);
                Ok(())
            }
            other => {
                let name = other.type_name();
                Err(self.error(format!("append to a {name}")))
            }
        }
    }

    fn extend_dict(&mut self, items: Vec<PyValue>, depth: usize) -> Result<()> {
        if !items.len().is_multiple_of(2) {
            return Err(self.error("odd number of dict items"));
        }
        let mut pairs = Vec::with_capacity(items.len() / 2);
        let mut items = items.into_iter();
        while let (Some(key), Some(value)) = (items.next(), items.next()) {
            pairs.push((key, value));
        }
        match self.top_container(depth)? {
            PyValue::Dict(dict) => {
                // Repeated keys are kept; [`PyValue::get`] finds the last, as Python keeps it.
                dict.extend(pairs);
                Ok(())
            }
            other => {
                let name = other.type_name();
                Err(self.error(format!("set items of a {name}")))
            }
        }
    }

    fn global(&self, module: &str, name: &str) -> Result<Global> {
        Ok(match (module, name) {
            ("numpy.core.multiarray" | "numpy._core.multiarray", "_reconstruct") => {
                Global::Reconstruct
            }
            ("numpy", "ndarray") => Global::NdarrayClass,
            ("numpy", "dtype") => Global::DtypeClass,
            ("numpy.core.multiarray" | "numpy._core.multiarray", "scalar") => Global::Scalar,
            ("_codecs", "encode") => Global::Encode,
            _ => {
                return Err(self.error(format!(
                    "the pickle refers to {module}.{name}; only NumPy arrays, NumPy scalars and \
                     Python's plain values (dict, list, tuple, str, bytes, int, float, bool, \
                     None) are read"
                )));
            }
        })
    }

    fn memo_get(&mut self, id: u32) -> Result<()> {
        let size = match self.memo.get(&id) {
            Some(Item::Value(value, _)) => count_values(value),
            Some(_) => 1,
            None => return Err(self.error(format!("memo {id} is not set"))),
        };
        // Counted before the copy is made, so that the bound holds for memory too.
        self.spend(size)?;
        let item = self.memo[&id].clone();
        self.stack.push(item);
        Ok(())
    }

    fn memo_put(&mut self, id: u32) -> Result<()> {
        let top = self
            .stack
            .last()
            .cloned()
            .ok_or_else(|| self.error("memo of an empty stack"))?;
        self.memo.insert(id, top);
        Ok(())
    }

    fn run(&mut self) -> Result<PyValue> {
        loop {
            if self.stack.len() > MAX_PICKLE_VALUES || self.marks.len() > MAX_DEPTH * 16 {
                return Err(self.error("stack too deep"));
            }
            let opcode = self.byte()?;
            match opcode {
                0x80 => {
                    let protocol = self.byte()?;
                    if !(2..=5).contains(&protocol) {
                        return Err(self.error(format!("pickle protocol {protocol}")));
                    }
                }
                0x95 => {
                    self.take(8)?; // FRAME: the length of the frame that follows
                }
                b'.' => {
                    let (value, _) = self.pop_value()?;
                    if !self.stack.is_empty() || !self.marks.is_empty() {
                        return Err(self.error("values left on the stack at STOP"));
                    }
                    return Ok(value);
                }
                b'(' => self.marks.push(self.stack.len()),
                b'0' => {
                    self.pop()?;
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'2' => {
                    let top = self
                        .stack
                        .last()
                        .cloned()
                        .ok_or_else(|| self.error("DUP of an empty stack"))?;
                    self.stack.push(top);
                }
                b'q' => {
                    let id = self.byte()?;
                    self.memo_put(u32::from(id))?;
                }
                b'r' => {
                    let id = self.u32()?;
                    self.memo_put(id)?;
                }
                0x94 => {
                    let id =
                        u32::try_from(self.memo.len()).map_err(|_| self.error("memo too large"))?;
                    self.memo_put(id)?;
                }
                b'h' => {
                    let id = self.byte()?;
                    self.memo_get(u32::from(id))?;
                }
                b'j' => {
                    let id = self.u32()?;
                    self.memo_get(id)?;
                }
                b'N' => self.push(PyValue::None)?,
                0x88 => self.push(PyValue::Bool(true))?,
                0x89 => self.push(PyValue::Bool(false))?,
                b'J' => {
                    let value = i32::from_le_bytes(self.take(4)?.try_into().expect("4"));
                    self.push(PyValue::Int(i64::from(value)))?;
                }
                b'K' => {
                    let value = self.byte()?;
                    self.push(PyValue::Int(i64::from(value)))?;
                }
                b'M' => {
                    let value = u16::from_le_bytes(self.take(2)?.try_into().expect("2"));
                    self.push(PyValue::Int(i64::from(value)))?;
                }
                0x8a => {
                    let length = self.byte()?;
                    let bytes = self.take(usize::from(length))?;
                    if bytes.len() > 8 {
                        return Err(self.error("integer wider than 64 bits"));
                    }
                    let negative = bytes.last().is_some_and(|b| b & 0x80 != 0);
                    let mut buffer = if negative { [0xff; 8] } else { [0; 8] };
                    buffer[..bytes.len()].copy_from_slice(bytes);
                    self.push(PyValue::Int(i64::from_le_bytes(buffer)))?;
                }
                b'G' => {
                    let value = f64::from_be_bytes(self.take(8)?.try_into().expect("8"));
                    self.push(PyValue::Float(value))?;
                }
                b'C' => {
                    let length = self.byte()?;
                    let bytes = self.sized(u64::from(length))?;
                    self.push(PyValue::Bytes(bytes))?;
                }
                b'B' => {
                    let length = self.u32()?;
                    let bytes = self.sized(u64::from(length))?;
                    self.push(PyValue::Bytes(bytes))?;
                }
                0x8e | 0x96 => {
                    let length = self.u64()?;
                    let bytes = self.sized(length)?;
                    self.push(PyValue::Bytes(bytes))?;
                }
                0x8c | b'U' => {
                    let length = self.byte()?;
                    let bytes = self.sized(u64::from(length))?;
                    let value = self.string(bytes)?;
                    self.push(value)?;
                }
                b'X' | b'T' => {
                    let length = self.u32()?;
                    let bytes = self.sized(u64::from(length))?;
                    let value = self.string(bytes)?;
                    self.push(value)?;
                }
                0x8d => {
                    let length = self.u64()?;
                    let bytes = self.sized(length)?;
                    let value = self.string(bytes)?;
                    self.push(value)?;
                }
                b')' => self.push(PyValue::Tuple(Vec::new()))?,
                0x85..=0x87 => {
                    let count = usize::from(opcode - 0x84);
                    let mut items = Vec::with_capacity(count);
                    for _ in 0..count {
                        items.push(self.pop()?);
                    }
                    items.reverse();
                    self.push_tuple(items)?;
                }
                b't' => {
                    let items = self.pop_mark()?;
                    self.push_tuple(items)?;
                }
                b']' => self.push(PyValue::List(Vec::new()))?,
                b'l' => {
                    let items = self.pop_mark()?;
                    let (items, depth) = self.values(items)?;
                    self.push_at(PyValue::List(items), depth)?;
                }
                b'a' => {
                    let (value, depth) = self.pop_value()?;
                    self.extend_list(vec![value], depth + 1)?;
                }
                b'e' => {
                    let items = self.pop_mark()?;
                    let (items, depth) = self.values(items)?;
                    self.extend_list(items, depth)?;
                }
                b'}' => self.push(PyValue::Dict(Vec::new()))?,
                b'd' => {
                    let items = self.pop_mark()?;
                    let (items, depth) = self.values(items)?;
                    self.push(PyValue::Dict(Vec::new()))?;
                    self.extend_dict(items, depth)?;
                }
                b's' => {
                    let (value, value_depth) = self.pop_value()?;
                    let (key, key_depth) = self.pop_value()?;
                    self.extend_dict(vec![key, value], value_depth.max(key_depth) + 1)?;
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    let (items, depth) = self.values(items)?;
                    self.extend_dict(items, depth)?;
                }
                b'c' => {
                    let module = self.line()?;
                    let name = self.line()?;
                    let global = self.global(&module, &name)?;
                    self.stack.push(Item::Global(global));
                }
                0x93 => {
                    let (name, _) = self.pop_value()?;
                    let (module, _) = self.pop_value()?;
                    let (PyValue::Str(module), PyValue::Str(name)) = (module, name) else {
                        return Err(self.error("STACK_GLOBAL of non-strings"));
                    };
                    let global = self.global(&module, &name)?;
                    self.stack.push(Item::Global(global));
                }
                b'R' => {
                    let arguments = self.pop_tuple("REDUCE")?;
                    let callable = self.pop()?;
                    let item = self.reduce(callable, arguments)?;
                    self.stack.push(item);
                }
                b'b' => {
                    let state = self.pop_tuple("BUILD")?;
                    let object = self.pop()?;
                    let item = self.build(object, state)?;
                    self.stack.push(item);
                }
                other => {
                    return Err(self.error(format!(
                        "opcode 0x{other:02x} is not read (only protocols 2 to 5, no objects \
                         of classes)"
                    )));
                }
            }
        }
    }

    /// A tuple of plain values, or of items where NumPy's reduce arguments and array states
    /// hold the `ndarray` class or a dtype.
    fn push_tuple(&mut self, items: Vec<Item>) -> Result<()> {
        if items.iter().all(|i| matches!(i, Item::Value(..))) {
            let (values, depth) = self.values(items)?;
            return self.push_at(PyValue::Tuple(values), depth);
        }
        if items.iter().any(|i| matches!(i, Item::Tuple(_))) {
            return Err(self.error("a tuple of NumPy objects inside another"));
        }
        self.spend(items.len())?;
        self.stack.push(Item::Tuple(items));
        Ok(())
    }

    /// The items of the tuple on top of the stack (REDUCE's arguments, BUILD's state).
    fn pop_tuple(&mut self, opcode: &str) -> Result<Vec<Item>> {
        match self.pop()? {
            Item::Tuple(items) => Ok(items),
            Item::Value(PyValue::Tuple(values), depth) => Ok(values
                .into_iter()
                .map(|v| Item::Value(v, depth.saturating_sub(1)))
                .collect()),
            other => Err(self.error(format!("{opcode} of {other:?}, not a tuple"))),
        }
    }

    fn reduce(&self, callable: Item, arguments: Vec<Item>) -> Result<Item> {
        match (callable, arguments.as_slice()) {
            (Item::Global(Global::Reconstruct), _) => Ok(Item::ArrayStub),
            (Item::Global(Global::DtypeClass), [Item::Value(PyValue::Str(descr), _), ..]) => {
                Ok(Item::Dtype {
                    descr: descr.clone(),
                    byte_order: '=',
                })
            }
            (
                Item::Global(Global::Scalar),
                [
                    Item::Dtype { descr, byte_order },
                    Item::Value(PyValue::Bytes(bytes), _),
                ],
            ) => {
                let values = decode_numbers(descr, *byte_order, bytes)
                    .map_err(|message| self.error(message))?;
                let value = match (values.as_slice(), descr.as_bytes()[0]) {
                    ([value], b'f') => PyValue::Float(*value),
                    ([value], b'b') => PyValue::Bool(*value != 0.0),
                    ([value], _) => PyValue::Int(*value as i64),
                    _ => return Err(self.error("numpy scalar() of more than one element")),
                };
                Ok(Item::Value(value, 0))
            }
            // Protocol 2 writes bytes as _codecs.encode(latin-1 text, 'latin1').
            (Item::Global(Global::Encode), [Item::Value(PyValue::Str(text), _), ..]) => {
                Ok(Item::Value(
                    PyValue::Bytes(text.chars().map(|c| c as u32 as u8).collect()),
                    0,
                ))
            }
            (callable, arguments) => Err(self.error(format!(
                "REDUCE of {callable:?} with arguments {arguments:?}"
            ))),
        }
    }

    fn build(&self, object: Item, state: Vec<Item>) -> Result<Item> {
        match object {
            Item::Dtype { descr, .. } => {
                // (version, byte order, ...)
                let byte_order = match state.get(1) {
                    Some(Item::Value(PyValue::Str(order), _)) => {
                        order.chars().next().unwrap_or('=')
                    }
                    _ => '=',
                };
                Ok(Item::Dtype { descr, byte_order })
            }
            Item::ArrayStub => {
                // (version, shape, dtype, is_fortran, data)
                let Ok(
                    [
                        _,
                        Item::Value(PyValue::Tuple(shape), _),
                        Item::Dtype { descr, byte_order },
                        Item::Value(fortran, _),
                        Item::Value(data, depth),
                    ],
                ) = <[Item; 5]>::try_from(state)
                else {
                    return Err(
                        self.error("array state is not (version, shape, dtype, order, data)")
                    );
                };
                let shape: Vec<usize> = shape
                    .iter()
                    .map(|d| match d {
                        PyValue::Int(d) if *d >= 0 => Ok(*d as usize),
                        _ => Err(self.error("array shape is not non-negative integers")),
                    })
                    .collect::<Result<_>>()?;
                let count = shape
                    .iter()
                    .try_fold(1usize, |n, &d| n.checked_mul(d))
                    .filter(|&n| n <= MAX_PICKLE_VALUES)
                    .ok_or_else(|| self.error("array too large"))?;
                let fortran = fortran == PyValue::Bool(true);
                let elements = if descr.starts_with('O') {
                    let PyValue::List(objects) = data else {
                        return Err(self.error("object array data is not a list"));
                    };
                    if objects.len() != count {
                        return Err(self.error("object array data does not fill its shape"));
                    }
                    Elements::Objects(c_order(objects, &shape, fortran))
                } else {
                    let PyValue::Bytes(bytes) = data else {
                        return Err(self.error("numeric array data is not bytes"));
                    };
                    let values = decode_numbers(&descr, byte_order, &bytes)
                        .map_err(|message| self.error(message))?;
                    if values.len() != count {
                        return Err(self.error(format!(
                            "array of shape {shape:?} has {} elements of data",
                            values.len()
                        )));
                    }
                    Elements::Numbers(c_order(values, &shape, fortran))
                };
                // The array stands where its data list stood: the same depth.
                Ok(Item::Value(
                    PyValue::Array(NdArray { shape, elements }),
                    depth,
                ))
            }
            other => Err(self.error(format!("BUILD of {other:?}"))),
        }
    }
}

/// Decodes `bytes` as numbers of NumPy type string `descr` (`f8`, `i4`, `u1`, `b1`, ...).
fn decode_numbers(
    descr: &str,
    byte_order: char,
    bytes: &[u8],
) -> std::result::Result<Vec<f64>, String> {
    let big = byte_order == '>';
    let (kind, size) = descr.split_at(1);
    let size: usize = size
        .parse()
        .map_err(|_| format!("dtype {descr} is not a numeric type"))?;
    if ![1, 2, 4, 8].contains(&size) {
        return Err(format!(
            "dtype {descr} is not read (elements of 1, 2, 4 or 8 bytes)"
        ));
    }
    if !bytes.len().is_multiple_of(size) {
        return Err(format!(
            "{} bytes are not whole {descr} elements",
            bytes.len()
        ));
    }
    let word = |chunk: &[u8]| {
        let mut buffer = [0u8; 8];
        if big {
            buffer[8 - size..].copy_from_slice(chunk);
            u64::from_be_bytes(buffer)
        } else {
            buffer[..size].copy_from_slice(chunk);
            u64::from_le_bytes(buffer)
        }
    };
    let sign_extend = |bits: u64| {
        let shift = 64 - 8 * size as u32;
        ((bits << shift) as i64) >> shift
    };
    bytes
        .chunks_exact(size)
        .map(|chunk| {
            let bits = word(chunk);
            Ok(match (kind, size) {
                ("f", 8) => f64::from_bits(bits),
                ("f", 4) => f64::from(f32::from_bits(bits as u32)),
                ("f", 2) => half_to_f64(bits as u16),
                ("i", 1 | 2 | 4 | 8) => sign_extend(bits) as f64,
                ("u", 1 | 2 | 4 | 8) => bits as f64,
                ("b", 1) => f64::from(u8::from(bits != 0)),
                _ => return Err(format!("dtype {descr} is not read")),
            })
        })
        .collect()
}

fn half_to_f64(bits: u16) -> f64 {
    let sign = if bits & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exponent = i32::from((bits >> 10) & 0x1f);
    let fraction = f64::from(bits & 0x3ff);
    sign * match exponent {
        0 => fraction * 2f64.powi(-24),
        31 if fraction == 0.0 => f64::INFINITY,
        31 => f64::NAN,
        _ => (1.0 + fraction / 1024.0) * 2f64.powi(exponent - 15),
    }
}

/// `values` (Fortran order if `fortran`) in C order.
fn c_order<T: Clone>(values: Vec<T>, shape: &[usize], fortran: bool) -> Vec<T> {
    if !fortran || shape.len() < 2 {
        return values;
    }
    let count = values.len();
    let mut out = Vec::with_capacity(count);
    let mut index = vec![0usize; shape.len()];
    for _ in 0..count {
        // Fortran offset of the C-order multi-index.
        let mut offset = 0;
        let mut stride = 1;
        for (axis, &i) in index.iter().enumerate() {
            offset += i * stride;
            stride *= shape[axis];
        }
        out.push(values[offset].clone());
        for axis in (0..shape.len()).rev() {
            index[axis] += 1;
            if index[axis] < shape[axis] {
                break;
            }
            index[axis] = 0;
        }
    }
    out
}

fn count_values(value: &PyValue) -> usize {
    1 + match value {
        PyValue::List(items) | PyValue::Tuple(items) => items.iter().map(count_values).sum(),
        PyValue::Dict(items) => items
            .iter()
            .map(|(k, v)| count_values(k) + count_values(v))
            .sum(),
        PyValue::Array(NdArray {
            elements: Elements::Objects(items),
            ..
        }) => items.iter().map(count_values).sum(),
        PyValue::Array(NdArray {
            elements: Elements::Numbers(values),
            ..
        }) => values.len(),
        _ => 0,
    }
}

/// Writes `value` as a protocol-3 pickle, as NumPy's `np.save` writes object arrays: arrays
/// by `numpy.core.multiarray._reconstruct` (which NumPy 1 and 2 both load), float arrays as
/// little-endian `f8`, no memo.
pub fn write_pickle(value: &PyValue) -> Vec<u8> {
    let mut out = vec![0x80, 3];
    write_value(&mut out, value);
    out.push(b'.');
    out
}

fn write_str(out: &mut Vec<u8>, text: &str) {
    out.push(b'X');
    out.extend((text.len() as u32).to_le_bytes());
    out.extend(text.as_bytes());
}

fn write_bytes(out: &mut Vec<u8>, bytes: &[u8]) {
    if bytes.len() < 256 {
        out.push(b'C');
        out.push(bytes.len() as u8);
    } else {
        out.push(b'B');
        out.extend((bytes.len() as u32).to_le_bytes());
    }
    out.extend(bytes);
}

fn write_int(out: &mut Vec<u8>, value: i64) {
    match i32::try_from(value) {
        Ok(small) => {
            out.push(b'J');
            out.extend(small.to_le_bytes());
        }
        Err(_) => {
            out.push(0x8a);
            out.push(8);
            out.extend(value.to_le_bytes());
        }
    }
}

/// `numpy.dtype(descr, False, True)` with its state (byte order and flags), as NumPy pickles
/// a dtype.
fn write_dtype(out: &mut Vec<u8>, descr: &str, byte_order: &str, flags: i64) {
    out.extend(b"cnumpy\ndtype\n");
    write_str(out, descr);
    out.extend([0x89, 0x88, 0x87, b'R', b'(']);
    write_int(out, 3);
    write_str(out, byte_order);
    out.extend(b"NNN");
    write_int(out, -1);
    write_int(out, -1);
    write_int(out, flags);
    out.extend([b't', b'b']);
}

fn write_value(out: &mut Vec<u8>, value: &PyValue) {
    match value {
        PyValue::None => out.push(b'N'),
        PyValue::Bool(true) => out.push(0x88),
        PyValue::Bool(false) => out.push(0x89),
        PyValue::Int(v) => write_int(out, *v),
        PyValue::Float(v) => {
            out.push(b'G');
            out.extend(v.to_be_bytes());
        }
        PyValue::Str(text) => write_str(out, text),
        PyValue::Bytes(bytes) => write_bytes(out, bytes),
        PyValue::List(items) => {
            out.push(b']');
            if !items.is_empty() {
                out.push(b'(');
                items.iter().for_each(|item| write_value(out, item));
                out.push(b'e');
            }
        }
        PyValue::Tuple(items) => {
            out.push(b'(');
            items.iter().for_each(|item| write_value(out, item));
            out.push(b't');
        }
        PyValue::Dict(items) => {
            out.push(b'}');
            if !items.is_empty() {
                out.push(b'(');
                for (key, value) in items {
                    write_value(out, key);
                    write_value(out, value);
                }
                out.push(b'u');
            }
        }
        PyValue::Array(array) => {
            // _reconstruct(ndarray, (0,), b'b'), then BUILD with
            // (1, shape, dtype, is_fortran, data).
            out.extend(b"cnumpy.core.multiarray\n_reconstruct\n");
            out.extend(b"cnumpy\nndarray\n");
            write_int(out, 0);
            out.push(0x85);
            write_bytes(out, b"b");
            out.extend([0x87, b'R', b'(']);
            write_int(out, 1);
            write_value(
                out,
                &PyValue::Tuple(
                    array
                        .shape
                        .iter()
                        .map(|&d| PyValue::Int(d as i64))
                        .collect(),
                ),
            );
            match &array.elements {
                Elements::Numbers(values) => {
                    write_dtype(out, "f8", "<", 0);
                    out.push(0x89);
                    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
                    write_bytes(out, &bytes);
                }
                Elements::Objects(items) => {
                    write_dtype(out, "O8", "|", 63);
                    out.push(0x89);
                    write_value(out, &PyValue::List(items.clone()));
                }
            }
            out.extend([b't', b'b']);
        }
    }
}

fn parse_error(message: String) -> HoldfastError {
    HoldfastError::new(ErrorKind::Parse, message)
}
