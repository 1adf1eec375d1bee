//! Command-line values of the library's enums, parsed from their names: the
//! library keeps clap out of its types, and `--help` still lists the values.

use std::str::FromStr;

use clap::builder::{PossibleValuesParser, TypedValueParser};

/// A parser that accepts exactly `names` and turns one into a `T`.
pub fn one_of<T>(names: impl IntoIterator<Item = &'static str>) -> impl TypedValueParser<Value = T>
where
    T: FromStr + Clone + Send + Sync + 'static,
    T::Err: std::fmt::Debug,
{
    PossibleValuesParser::new(names).map(|s| s.parse::<T>().expect("the parser admits only listed names"))
}
