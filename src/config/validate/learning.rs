//! `[learning]`: the network, the rules, the horizons and the library.

use std::path::{Path, PathBuf};

use super::super::keys;
use super::super::raw::RawLearning;
use super::{or_default, ConfigError};
use crate::core::action::NetKind;
use crate::core::learn::trainset::Rules;

/// The validated `[learning]` settings.
#[derive(Debug, Clone, PartialEq)]
pub struct LearnConfig {
    /// Network kind.
    pub kind: NetKind,
    /// The explorer's and the training sets' rules: robust, or the paper's as written.
    pub rules: Rules,
    /// Least exploration, s.
    pub explore_s: f64,
    /// Retrain on alarm.
    pub retrain: bool,
    /// Retrain window, s.
    pub recent_s: f64,
    /// Brief exploration, s.
    pub retrain_explore_s: f64,
    /// A retrain's least training accuracy, as a share of the driving network's.
    pub retrain_min_accuracy_ratio: f64,
    /// Library folder.
    pub library: PathBuf,
    /// Start from the library.
    pub start_from_library: bool,
    /// Robot name in the library.
    pub robot: Option<String>,
    /// Seed.
    pub seed: u64,
}

/// `[learning]`.
pub(super) fn learning(l: RawLearning, path: &Path) -> Result<LearnConfig, ConfigError> {
    let kind = l.kind.unwrap_or(NetKind::Reactive);
    let rules = l.rules.unwrap_or(Rules::Robust);
    let learning = LearnConfig {
        kind,
        rules,
        explore_s: or_default(path, "learning.explore_s", l.explore_s)?,
        retrain: l.retrain.unwrap_or(keys::key("learning.retrain").flag()),
        recent_s: or_default(path, "learning.recent_s", l.recent_s)?,
        retrain_explore_s: or_default(path, "learning.retrain_explore_s", l.retrain_explore_s)?,
        retrain_min_accuracy_ratio: or_default(
            path,
            "learning.retrain_min_accuracy_ratio",
            l.retrain_min_accuracy_ratio,
        )?,
        library: PathBuf::from(
            l.library
                .unwrap_or_else(|| keys::key("learning.library").text().into()),
        ),
        start_from_library: l
            .start_from_library
            .unwrap_or(keys::key("learning.start_from_library").flag()),
        robot: l.robot,
        seed: or_default(path, "learning.seed", l.seed)?,
    };
    Ok(learning)
}
