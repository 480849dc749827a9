//! The parsed form of `.lcm` files.

use std::path::PathBuf;

/// The primitive types of LCM, by their LCM names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Primitive {
    Int8,
    Int16,
    Int32,
    Int64,
    Byte,
    Float,
    Double,
    String,
    Boolean,
}

impl Primitive {
    pub fn from_lcm(name: &str) -> Option<Primitive> {
        Some(match name {
            "int8_t" => Primitive::Int8,
            "int16_t" => Primitive::Int16,
            "int32_t" => Primitive::Int32,
            "int64_t" => Primitive::Int64,
            "byte" => Primitive::Byte,
            "float" => Primitive::Float,
            "double" => Primitive::Double,
            "string" => Primitive::String,
            "boolean" => Primitive::Boolean,
            _ => return None,
        })
    }

    pub fn lcm_name(self) -> &'static str {
        match self {
            Primitive::Int8 => "int8_t",
            Primitive::Int16 => "int16_t",
            Primitive::Int32 => "int32_t",
            Primitive::Int64 => "int64_t",
            Primitive::Byte => "byte",
            Primitive::Float => "float",
            Primitive::Double => "double",
            Primitive::String => "string",
            Primitive::Boolean => "boolean",
        }
    }

    pub fn rust_name(self) -> &'static str {
        match self {
            Primitive::Int8 => "i8",
            Primitive::Int16 => "i16",
            Primitive::Int32 => "i32",
            Primitive::Int64 => "i64",
            Primitive::Byte => "u8",
            Primitive::Float => "f32",
            Primitive::Double => "f64",
            Primitive::String => "String",
            Primitive::Boolean => "bool",
        }
    }

    /// Integer types can size a variable array.
    pub fn is_integer(self) -> bool {
        matches!(
            self,
            Primitive::Int8 | Primitive::Int16 | Primitive::Int32 | Primitive::Int64
        )
    }
}

/// A member's type: a primitive, or a struct by its fully qualified LCM name.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum TypeRef {
    Primitive(Primitive),
    Struct(String),
}

/// One array dimension. `size` is the text as written: lcm-gen hashes it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Dim {
    Const { size: usize, text: String },
    Var { member: String },
}

impl Dim {
    /// lcm-gen's `lcm_array_size_t`: LCM_CONST = 0, LCM_VAR = 1.
    pub fn mode(&self) -> u8 {
        match self {
            Dim::Const { .. } => 0,
            Dim::Var { .. } => 1,
        }
    }

    pub fn size_text(&self) -> &str {
        match self {
            Dim::Const { text, .. } => text,
            Dim::Var { member } => member,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    pub name: String,
    pub ty: TypeRef,
    pub dims: Vec<Dim>,
    pub doc: Vec<String>,
    pub line: usize,
}

/// A constant's value, validated against its type.
#[derive(Debug, Clone, PartialEq)]
pub enum ConstValue {
    Int(i64),
    Float(f64),
}

#[derive(Debug, Clone, PartialEq)]
pub struct Const {
    pub name: String,
    pub ty: Primitive,
    pub value: ConstValue,
    /// As written in the file.
    pub text: String,
    pub doc: Vec<String>,
    pub line: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Struct {
    /// Package, possibly dotted; empty for none.
    pub package: String,
    /// The short name, e.g. `hand_pose_t`.
    pub name: String,
    pub members: Vec<Member>,
    pub consts: Vec<Const>,
    pub doc: Vec<String>,
    pub file: PathBuf,
    pub line: usize,
}

impl Struct {
    /// `package.name`, or `name` without a package.
    pub fn full_name(&self) -> String {
        if self.package.is_empty() {
            self.name.clone()
        } else {
            format!("{}.{}", self.package, self.name)
        }
    }
}
