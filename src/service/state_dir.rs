//! The state directory: systemd's StateDirectory= (passed as
//! STATE_DIRECTORY) when running as a service, else the configured one.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[error("state directory {}: {source}", path.display())]
pub struct StateDirError {
    pub path: PathBuf,
    pub source: std::io::Error,
}

/// Resolves the state directory and creates it if it does not exist.
pub fn open(configured: &Path) -> Result<PathBuf, StateDirError> {
    let path = choose(std::env::var_os("STATE_DIRECTORY"), configured);
    std::fs::create_dir_all(&path).map_err(|source| StateDirError {
        path: path.clone(),
        source,
    })?;
    Ok(path)
}

/// STATE_DIRECTORY is a colon-separated list, one entry per directory of
/// StateDirectory=; pickcell's unit names one, so the first is ours.
fn choose(env: Option<OsString>, configured: &Path) -> PathBuf {
    env.as_ref()
        .and_then(|list| std::env::split_paths(list).next())
        .filter(|dir| !dir.as_os_str().is_empty())
        .unwrap_or_else(|| configured.to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn systemds_directory_wins_over_the_configured_one() {
        let configured = Path::new("/var/lib/pickcell");
        assert_eq!(
            choose(Some("/var/lib/cell7:/var/lib/other".into()), configured),
            Path::new("/var/lib/cell7")
        );
        assert_eq!(choose(None, configured), configured);
        assert_eq!(choose(Some("".into()), configured), configured);
    }
}
