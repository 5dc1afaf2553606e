//! Any serde value as a [`Tree`] of plain values, the form a binding turns
//! into its language's objects in one generic walk (the Python bindings:
//! dicts, lists and numpy arrays). Unlike JSON it keeps every `f64` as is
//! (infinite robustness, NaN model errors), and it keeps a struct's field
//! order.

use std::borrow::Cow;

use serde::ser::{self, Serialize};

/// A serialized value.
#[derive(Debug, Clone, PartialEq)]
pub enum Tree {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    List(Vec<Tree>),
    /// A struct or a map, in field order.
    Map(Vec<(Cow<'static, str>, Tree)>),
}

/// `value` as a [`Tree`].
pub fn to_tree<T: Serialize + ?Sized>(value: &T) -> Result<Tree, TreeError> {
    value.serialize(TreeSerializer)
}

/// What cannot be a [`Tree`]: a map key that is not a string, an integer beyond `i64`.
#[derive(Debug)]
pub struct TreeError(pub String);

impl std::fmt::Display for TreeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for TreeError {}
impl ser::Error for TreeError {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        TreeError(msg.to_string())
    }
}

struct TreeSerializer;

/// A list or tuple being built.
pub struct ListBuilder(Vec<Tree>);
/// A map or struct being built (`key`: a map's pending key).
pub struct MapBuilder {
    entries: Vec<(Cow<'static, str>, Tree)>,
    key: Option<String>,
}

type R = Result<Tree, TreeError>;

impl ser::Serializer for TreeSerializer {
    type Ok = Tree;
    type Error = TreeError;
    type SerializeSeq = ListBuilder;
    type SerializeTuple = ListBuilder;
    type SerializeTupleStruct = ListBuilder;
    type SerializeTupleVariant = ListBuilder;
    type SerializeMap = MapBuilder;
    type SerializeStruct = MapBuilder;
    type SerializeStructVariant = MapBuilder;

    fn serialize_bool(self, v: bool) -> R {
        Ok(Tree::Bool(v))
    }
    fn serialize_i8(self, v: i8) -> R {
        Ok(Tree::Int(v.into()))
    }
    fn serialize_i16(self, v: i16) -> R {
        Ok(Tree::Int(v.into()))
    }
    fn serialize_i32(self, v: i32) -> R {
        Ok(Tree::Int(v.into()))
    }
    fn serialize_i64(self, v: i64) -> R {
        Ok(Tree::Int(v))
    }
    fn serialize_u8(self, v: u8) -> R {
        Ok(Tree::Int(v.into()))
    }
    fn serialize_u16(self, v: u16) -> R {
        Ok(Tree::Int(v.into()))
    }
    fn serialize_u32(self, v: u32) -> R {
        Ok(Tree::Int(v.into()))
    }
    fn serialize_u64(self, v: u64) -> R {
        i64::try_from(v).map(Tree::Int).map_err(|_| TreeError(format!("{v} does not fit in an i64")))
    }
    fn serialize_f32(self, v: f32) -> R {
        Ok(Tree::Float(v.into()))
    }
    fn serialize_f64(self, v: f64) -> R {
        Ok(Tree::Float(v))
    }
    fn serialize_char(self, v: char) -> R {
        Ok(Tree::Str(v.to_string()))
    }
    fn serialize_str(self, v: &str) -> R {
        Ok(Tree::Str(v.to_owned()))
    }
    fn serialize_bytes(self, v: &[u8]) -> R {
        Ok(Tree::List(v.iter().map(|&b| Tree::Int(b.into())).collect()))
    }
    fn serialize_none(self) -> R {
        Ok(Tree::None)
    }
    fn serialize_some<T: Serialize + ?Sized>(self, value: &T) -> R {
        value.serialize(self)
    }
    fn serialize_unit(self) -> R {
        Ok(Tree::None)
    }
    fn serialize_unit_struct(self, _: &'static str) -> R {
        Ok(Tree::None)
    }
    fn serialize_unit_variant(self, _: &'static str, _: u32, variant: &'static str) -> R {
        Ok(Tree::Str(variant.to_owned()))
    }
    fn serialize_newtype_struct<T: Serialize + ?Sized>(self, _: &'static str, value: &T) -> R {
        value.serialize(self)
    }
    fn serialize_newtype_variant<T: Serialize + ?Sized>(self, _: &'static str, _: u32, variant: &'static str, value: &T) -> R {
        Ok(Tree::Map(vec![(Cow::Borrowed(variant), value.serialize(self)?)]))
    }
    fn serialize_seq(self, len: Option<usize>) -> Result<ListBuilder, TreeError> {
        Ok(ListBuilder(Vec::with_capacity(len.unwrap_or(0))))
    }
    fn serialize_tuple(self, len: usize) -> Result<ListBuilder, TreeError> {
        self.serialize_seq(Some(len))
    }
    fn serialize_tuple_struct(self, _: &'static str, len: usize) -> Result<ListBuilder, TreeError> {
        self.serialize_seq(Some(len))
    }
    fn serialize_tuple_variant(self, _: &'static str, _: u32, _: &'static str, len: usize) -> Result<ListBuilder, TreeError> {
        self.serialize_seq(Some(len))
    }
    fn serialize_map(self, len: Option<usize>) -> Result<MapBuilder, TreeError> {
        Ok(MapBuilder { entries: Vec::with_capacity(len.unwrap_or(0)), key: None })
    }
    fn serialize_struct(self, _: &'static str, len: usize) -> Result<MapBuilder, TreeError> {
        self.serialize_map(Some(len))
    }
    fn serialize_struct_variant(self, _: &'static str, _: u32, _: &'static str, len: usize) -> Result<MapBuilder, TreeError> {
        self.serialize_map(Some(len))
    }
}

impl ListBuilder {
    fn push<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), TreeError> {
        self.0.push(value.serialize(TreeSerializer)?);
        Ok(())
    }
}

/// The four list forms of serde (sequence, tuple, tuple struct, tuple variant) build a list alike.
macro_rules! list_forms {
    ($($trait:ident :: $method:ident),*) => {$(
        impl ser::$trait for ListBuilder {
            type Ok = Tree;
            type Error = TreeError;
            fn $method<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), TreeError> {
                self.push(value)
            }
            fn end(self) -> R {
                Ok(Tree::List(self.0))
            }
        }
    )*};
}
list_forms!(SerializeSeq::serialize_element, SerializeTuple::serialize_element, SerializeTupleStruct::serialize_field, SerializeTupleVariant::serialize_field);

impl ser::SerializeMap for MapBuilder {
    type Ok = Tree;
    type Error = TreeError;
    fn serialize_key<T: Serialize + ?Sized>(&mut self, key: &T) -> Result<(), TreeError> {
        match key.serialize(TreeSerializer)? {
            Tree::Str(s) => self.key = Some(s),
            Tree::Int(i) => self.key = Some(i.to_string()),
            other => return Err(TreeError(format!("a map key must be a string, got {other:?}"))),
        }
        Ok(())
    }
    fn serialize_value<T: Serialize + ?Sized>(&mut self, value: &T) -> Result<(), TreeError> {
        let key = self.key.take().ok_or_else(|| TreeError("a map value without a key".into()))?;
        self.entries.push((Cow::Owned(key), value.serialize(TreeSerializer)?));
        Ok(())
    }
    fn end(self) -> R {
        Ok(Tree::Map(self.entries))
    }
}
impl ser::SerializeStruct for MapBuilder {
    type Ok = Tree;
    type Error = TreeError;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, key: &'static str, value: &T) -> Result<(), TreeError> {
        self.entries.push((Cow::Borrowed(key), value.serialize(TreeSerializer)?));
        Ok(())
    }
    fn end(self) -> R {
        Ok(Tree::Map(self.entries))
    }
}
impl ser::SerializeStructVariant for MapBuilder {
    type Ok = Tree;
    type Error = TreeError;
    fn serialize_field<T: Serialize + ?Sized>(&mut self, key: &'static str, value: &T) -> Result<(), TreeError> {
        ser::SerializeStruct::serialize_field(self, key, value)
    }
    fn end(self) -> R {
        Ok(Tree::Map(self.entries))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(serde::Serialize)]
    struct Inner {
        depth: usize,
        truncated: bool,
    }
    #[derive(serde::Serialize)]
    struct Outer {
        robustness: Vec<f64>,
        label: Option<String>,
        inner: Inner,
        #[serde(flatten)]
        extra: Option<Inner>,
    }

    #[test]
    fn keeps_field_order_infinite_floats_and_flattened_fields() {
        let t = to_tree(&Outer { robustness: vec![f64::INFINITY, -1.5], label: None, inner: Inner { depth: 2, truncated: false }, extra: None }).unwrap();
        let Tree::Map(entries) = t else { panic!("not a map: {t:?}") };
        let keys: Vec<&str> = entries.iter().map(|(k, _)| k.as_ref()).collect();
        assert_eq!(keys, ["robustness", "label", "inner"]);
        assert_eq!(entries[0].1, Tree::List(vec![Tree::Float(f64::INFINITY), Tree::Float(-1.5)]));
        assert_eq!(entries[1].1, Tree::None);
        let with = to_tree(&Outer { robustness: vec![], label: Some("a".into()), inner: Inner { depth: 1, truncated: true }, extra: Some(Inner { depth: 3, truncated: true }) }).unwrap();
        let Tree::Map(entries) = with else { panic!() };
        assert_eq!(entries.iter().map(|(k, _)| k.as_ref()).collect::<Vec<_>>(), ["robustness", "label", "inner", "depth", "truncated"]);
        assert_eq!(entries[3].1, Tree::Int(3));
    }

    #[test]
    fn refuses_integers_beyond_i64() {
        assert!(to_tree(&u64::MAX).is_err());
    }
}
