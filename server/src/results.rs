//! A finished job's stored result JSON read back as the kind's typed result ([`typed_result`]),
//! so the doors and the model builder read fields, never JSON pointers.
//!
//! The round trip is total: serde_json writes a non-finite `f64` (the R² of a constant column,
//! the cost of a failed start) as `null`, and an `f64` does not deserialize from `null`. The
//! stored JSON is therefore read through [`NanTolerant`], which reads `null` as NaN wherever an
//! `f64` is wanted (also inside flattened structs). Infinities come back as NaN: the JSON
//! keeps no sign for them.

use calib_worker::ivs::IvsResult;
use calib_worker::job::{JobKind, JobResult};
use calib_worker::optimize::run::OptimizeResult;
use calib_worker::qss::QssResult;
use calib_worker::simulate::SimulateResult;
use calib_worker::sr::SrResult;
use calib_worker::testbench::TestbenchResult;
use calib_worker::vsensor::VsensorResult;
use serde::Deserialize;
use serde::de::value::BorrowedStrDeserializer;
use serde::de::{self, DeserializeSeed, Deserializer, IntoDeserializer, Visitor};
use serde_json::{Map, Value};

use crate::error::Error;

/// A dataset a job produced, as the runner lists it beside the result (`produced_datasets`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ProducedDataset {
    pub id: String,
    pub name: String,
}

/// A stored result: the worker's typed result and the datasets the job produced.
#[derive(Debug, Clone, PartialEq)]
pub struct StoredResult {
    pub result: JobResult,
    pub produced: Vec<ProducedDataset>,
}

/// The part of the stored JSON the server adds to the worker's result.
#[derive(Deserialize)]
struct Produced {
    #[serde(default)]
    produced_datasets: Vec<ProducedDataset>,
}

/// Reads `json`, the stored result of a job of `kind`, as the kind's typed result. An error
/// means the store holds something the server did not write (or a kind it does not know).
pub fn typed_result(kind: &str, json: &str) -> Result<StoredResult, String> {
    let value: Value = serde_json::from_str(json).map_err(|e| format!("result JSON: {e}"))?;
    let de = || NanTolerant::new(&value);
    let fail = |e: serde_json::Error| format!("a stored {kind} result does not read back: {e}");
    let result = match JobKind::parse(kind) {
        Some(JobKind::Qss) => JobResult::Qss(QssResult::deserialize(de()).map_err(fail)?),
        Some(JobKind::Ivs) => JobResult::Ivs(Box::new(IvsResult::deserialize(de()).map_err(fail)?)),
        Some(JobKind::Sr) => JobResult::Sr(Box::new(SrResult::deserialize(de()).map_err(fail)?)),
        Some(JobKind::Simulate) => {
            JobResult::Simulate(SimulateResult::deserialize(de()).map_err(fail)?)
        }
        Some(JobKind::Testbench) => {
            JobResult::Testbench(TestbenchResult::deserialize(de()).map_err(fail)?)
        }
        Some(JobKind::Vsensor) => {
            JobResult::Vsensor(Box::new(VsensorResult::deserialize(de()).map_err(fail)?))
        }
        Some(JobKind::Optimize) => {
            JobResult::Optimize(Box::new(OptimizeResult::deserialize(de()).map_err(fail)?))
        }
        #[cfg(feature = "test-jobs")]
        Some(JobKind::Spin) => {
            JobResult::Spin(calib_worker::job::SpinResult::deserialize(de()).map_err(fail)?)
        }
        None => return Err(format!("no job kind `{kind}`")),
    };
    let produced = Produced::deserialize(de()).map_err(fail)?.produced_datasets;
    Ok(StoredResult { result, produced })
}

/// [`typed_result`] on the blocking pool (a result can hold a whole transient's series); a
/// result that does not read back is an internal error.
pub async fn load(kind: &str, json: String) -> Result<StoredResult, Error> {
    let kind = kind.to_string();
    tokio::task::spawn_blocking(move || typed_result(&kind, &json))
        .await
        .map_err(Error::internal)?
        .map_err(Error::internal)
}

/// A JSON value as a deserializer that reads `null` as NaN where an `f64` (or `f32`) is
/// wanted, and otherwise as serde_json reads a value.
///
/// Values buffered by serde before their type is known (the fields of a `#[serde(flatten)]`
/// struct, read through `deserialize_map`) cannot say that they want an `f64`; there a `null`
/// is buffered as NaN (an `Option<f64>` there would read `Some(NaN)`; the result types flatten
/// only a struct of plain `f64`s, `ivs`'s `Score`).
#[derive(Clone, Copy)]
pub struct NanTolerant<'a> {
    value: &'a Value,
    /// A value of a map read by `deserialize_map` (perhaps buffered for a flattened struct).
    in_map: bool,
}

impl<'a> NanTolerant<'a> {
    pub fn new(value: &'a Value) -> Self {
        NanTolerant {
            value,
            in_map: false,
        }
    }
}

struct Seq<'a>(std::slice::Iter<'a, Value>);

impl<'de> de::SeqAccess<'de> for Seq<'de> {
    type Error = serde_json::Error;
    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, Self::Error> {
        self.0
            .next()
            .map(|v| seed.deserialize(NanTolerant::new(v)))
            .transpose()
    }
    fn size_hint(&self) -> Option<usize> {
        Some(self.0.len())
    }
}

struct MapAccess<'a> {
    iter: serde_json::map::Iter<'a>,
    value: Option<&'a Value>,
    in_map: bool,
}

impl<'a> MapAccess<'a> {
    fn new(map: &'a Map<String, Value>, in_map: bool) -> Self {
        MapAccess {
            iter: map.iter(),
            value: None,
            in_map,
        }
    }
}

impl<'de> de::MapAccess<'de> for MapAccess<'de> {
    type Error = serde_json::Error;
    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, Self::Error> {
        let Some((k, v)) = self.iter.next() else {
            return Ok(None);
        };
        self.value = Some(v);
        seed.deserialize(BorrowedStrDeserializer::new(k)).map(Some)
    }
    fn next_value_seed<V: DeserializeSeed<'de>>(
        &mut self,
        seed: V,
    ) -> Result<V::Value, Self::Error> {
        let value = self
            .value
            .take()
            .ok_or_else(|| de::Error::custom("a map value without its key"))?;
        seed.deserialize(NanTolerant {
            value,
            in_map: self.in_map,
        })
    }
    fn size_hint(&self) -> Option<usize> {
        Some(self.iter.len())
    }
}

/// An externally tagged enum variant with data: `{"variant": value}`.
struct Enum<'a> {
    variant: &'a str,
    value: &'a Value,
}

impl<'de> de::EnumAccess<'de> for Enum<'de> {
    type Error = serde_json::Error;
    type Variant = NanTolerant<'de>;
    fn variant_seed<V: DeserializeSeed<'de>>(
        self,
        seed: V,
    ) -> Result<(V::Value, Self::Variant), Self::Error> {
        let v = seed.deserialize(BorrowedStrDeserializer::new(self.variant))?;
        Ok((v, NanTolerant::new(self.value)))
    }
}

impl<'de> de::VariantAccess<'de> for NanTolerant<'de> {
    type Error = serde_json::Error;
    fn unit_variant(self) -> Result<(), Self::Error> {
        de::Deserialize::deserialize(self)
    }
    fn newtype_variant_seed<T: DeserializeSeed<'de>>(
        self,
        seed: T,
    ) -> Result<T::Value, Self::Error> {
        seed.deserialize(self)
    }
    fn tuple_variant<V: Visitor<'de>>(
        self,
        _len: usize,
        visitor: V,
    ) -> Result<V::Value, Self::Error> {
        self.deserialize_any(visitor)
    }
    fn struct_variant<V: Visitor<'de>>(
        self,
        _fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, Self::Error> {
        self.deserialize_any(visitor)
    }
}

impl<'de> Deserializer<'de> for NanTolerant<'de> {
    type Error = serde_json::Error;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.value {
            Value::Null if self.in_map => visitor.visit_f64(f64::NAN),
            Value::Null => visitor.visit_unit(),
            Value::Bool(b) => visitor.visit_bool(*b),
            Value::Number(n) => {
                if let Some(u) = n.as_u64() {
                    visitor.visit_u64(u)
                } else if let Some(i) = n.as_i64() {
                    visitor.visit_i64(i)
                } else {
                    visitor.visit_f64(n.as_f64().unwrap_or(f64::NAN))
                }
            }
            Value::String(s) => visitor.visit_borrowed_str(s),
            Value::Array(a) => visitor.visit_seq(Seq(a.iter())),
            Value::Object(o) => visitor.visit_map(MapAccess::new(o, false)),
        }
    }

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.value {
            Value::Null => visitor.visit_f64(f64::NAN),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_f32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.value {
            Value::Null => visitor.visit_f32(f32::NAN),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.value {
            Value::Null => visitor.visit_none(),
            _ => visitor.visit_some(self),
        }
    }

    fn deserialize_unit<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.value {
            Value::Null => visitor.visit_unit(),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(
        self,
        _name: &'static str,
        visitor: V,
    ) -> Result<V::Value, Self::Error> {
        visitor.visit_newtype_struct(self)
    }

    fn deserialize_map<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        match self.value {
            Value::Object(o) => visitor.visit_map(MapAccess::new(o, true)),
            _ => self.deserialize_any(visitor),
        }
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, Self::Error> {
        match self.value {
            Value::String(s) => visitor.visit_enum(s.as_str().into_deserializer()),
            Value::Object(o) if o.len() == 1 => {
                let (variant, value) = o.iter().next().expect("one entry");
                visitor.visit_enum(Enum { variant, value })
            }
            _ => Err(de::Error::invalid_type(
                de::Unexpected::Other("a value that is no enum variant"),
                &visitor,
            )),
        }
    }

    fn deserialize_ignored_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Self::Error> {
        visitor.visit_unit()
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 char str string
        bytes byte_buf unit_struct seq tuple tuple_struct struct identifier
    }
}

#[cfg(test)]
mod tests;
