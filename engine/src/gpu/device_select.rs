//! Which physical device to run on: discrete > integrated > virtual > CPU, unless the caller
//! (or the `SNF_DEVICE` environment variable) names one by index or by part of its name.

use ash::vk;

/// The environment variable that overrides the device choice (an index, or a case-insensitive
/// part of the device name such as `llvmpipe`).
pub const DEVICE_ENV: &str = "SNF_DEVICE";

/// How to choose the physical device.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum DeviceSelector {
    /// The `SNF_DEVICE` variable if set, else the best device by type.
    #[default]
    Auto,
    /// The device with this index in enumeration order.
    Index(usize),
    /// The first device whose name contains this text (case-insensitive).
    Name(String),
}

impl DeviceSelector {
    /// Parses `"3"` as an index and anything else as a name fragment.
    pub fn parse(text: &str) -> Self {
        match text.trim().parse::<usize>() {
            Ok(i) => DeviceSelector::Index(i),
            Err(_) => DeviceSelector::Name(text.trim().to_owned()),
        }
    }

    /// `Auto` resolved against the environment.
    pub fn resolve_env(&self) -> Self {
        match self {
            DeviceSelector::Auto => match std::env::var(DEVICE_ENV) {
                Ok(v) if !v.trim().is_empty() => DeviceSelector::parse(&v),
                _ => DeviceSelector::Auto,
            },
            other => other.clone(),
        }
    }
}

/// Rank of a device type; lower is preferred.
pub fn type_rank(ty: vk::PhysicalDeviceType) -> u32 {
    match ty {
        vk::PhysicalDeviceType::DISCRETE_GPU => 0,
        vk::PhysicalDeviceType::INTEGRATED_GPU => 1,
        vk::PhysicalDeviceType::VIRTUAL_GPU => 2,
        vk::PhysicalDeviceType::CPU => 3,
        _ => 4,
    }
}

/// Picks an index from `(name, type)` candidates for an already resolved selector (see
/// [`DeviceSelector::resolve_env`]); `Err` explains why nothing matched.
pub fn choose(candidates: &[(String, vk::PhysicalDeviceType)], selector: &DeviceSelector) -> Result<usize, String> {
    let listing =
        || candidates.iter().enumerate().map(|(i, (n, t))| format!("{i}: {n} ({t:?})")).collect::<Vec<_>>().join(", ");
    if candidates.is_empty() {
        return Err("the Vulkan loader reports no physical device with a compute queue (install mesa-vulkan-drivers for lavapipe)".into());
    }
    match selector {
        DeviceSelector::Index(i) if *i < candidates.len() => Ok(*i),
        DeviceSelector::Index(i) => Err(format!("device index {i} requested, available: {}", listing())),
        DeviceSelector::Name(n) => {
            let needle = n.to_lowercase();
            candidates
                .iter()
                .position(|(name, _)| name.to_lowercase().contains(&needle))
                .ok_or_else(|| format!("no device name contains {n:?}, available: {}", listing()))
        }
        DeviceSelector::Auto => Ok((0..candidates.len()).min_by_key(|&i| (type_rank(candidates[i].1), i)).unwrap_or(0)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn devs() -> Vec<(String, vk::PhysicalDeviceType)> {
        vec![
            ("llvmpipe (LLVM 15)".into(), vk::PhysicalDeviceType::CPU),
            ("Intel UHD".into(), vk::PhysicalDeviceType::INTEGRATED_GPU),
            ("NVIDIA H100".into(), vk::PhysicalDeviceType::DISCRETE_GPU),
        ]
    }

    #[test]
    fn prefers_discrete_then_integrated_then_cpu() {
        assert_eq!(choose(&devs(), &DeviceSelector::Auto), Ok(2));
        assert_eq!(choose(&devs()[..2], &DeviceSelector::Auto), Ok(1));
        assert!(choose(&devs(), &DeviceSelector::Index(99)).is_err());
        assert_eq!(choose(&devs(), &DeviceSelector::Name("nvidia".into())), Ok(2));
        assert_eq!(choose(&devs()[..2], &DeviceSelector::Name("LLVMPIPE".into())), Ok(0));
        assert_eq!(choose(&devs(), &DeviceSelector::Index(1)), Ok(1));
        let err = choose(&devs(), &DeviceSelector::Name("radeon".into())).unwrap_err();
        assert!(err.contains("radeon") && err.contains("llvmpipe"), "{err}");
    }

    #[test]
    fn parse_index_or_name() {
        assert_eq!(DeviceSelector::parse("2"), DeviceSelector::Index(2));
        assert_eq!(DeviceSelector::parse(" lavapipe "), DeviceSelector::Name("lavapipe".into()));
    }
}
