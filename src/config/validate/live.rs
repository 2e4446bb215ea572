//! `[live]`: who may watch `run --live`.

use std::path::Path;

use super::{or_default, ConfigError};

/// The validated `[live]` table.
#[derive(Debug, Clone, PartialEq)]
pub struct LiveConfig {
    /// Viewers at once.
    pub max_viewers: usize,
    /// Web origins let in (clients without an `Origin` header always are).
    pub allowed_origins: Vec<String>,
}

impl LiveConfig {
    pub(super) fn from_raw(
        r: Option<crate::config::raw::RawLive>,
        path: &Path,
    ) -> Result<Self, ConfigError> {
        let r = r.unwrap_or_default();
        let allowed_origins = r
            .allowed_origins
            .unwrap_or_else(|| vec!["https://app.foxglove.dev".into()]);
        for o in &allowed_origins {
            let ok = (o.starts_with("https://") || o.starts_with("http://"))
                && !o.ends_with('/')
                && !o.contains(char::is_whitespace);
            if !ok {
                return Err(ConfigError::Range {
                    path: path.to_path_buf(),
                    key: "live.allowed_origins",
                    value: format!("{o:?}"),
                    allowed: "web origins, scheme and host without a path: \
                              \"https://app.foxglove.dev\""
                        .into(),
                });
            }
        }
        Ok(LiveConfig {
            max_viewers: or_default(path, "live.max_viewers", r.max_viewers)? as usize,
            allowed_origins,
        })
    }
}
