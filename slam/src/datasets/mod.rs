//! Dataset adapters: converters from published data sets' own formats to sextant's.

pub mod real;
