//! Setting ranges, shared with every other config through `openvln-settings`.

pub use openvln_settings::{Interval, SettingError, check, check_int, check_list};
