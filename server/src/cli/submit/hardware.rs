//! This machine's description, and its reference timing (the server's reference solver on one problem).

use std::time::Duration;

use mapbench_evaluator::Format;
use mapbench_evaluator::solve::{reference_options, solve};
use serde_json::{Map, Value, json};

use super::Say;
use super::upload::{check, network};
use crate::cli::Failure;

/// This machine: CPU model, MHz, logical cores, memory, OS.
pub(super) fn describe() -> Value {
    let mut hw = Map::new();
    let cpuinfo = std::fs::read_to_string("/proc/cpuinfo").ok().map(|t| parse_cpuinfo(&t)).unwrap_or_default();
    let model = cpuinfo.model.or_else(macos_cpu);
    if let Some(m) = model {
        hw.insert("cpu".into(), m.into());
    }
    if let Some(mhz) = cpuinfo.mhz {
        hw.insert("mhz".into(), json!(mhz));
    }
    let cores = Some(cpuinfo.processors)
        .filter(|&n| n > 0)
        .or_else(|| std::thread::available_parallelism().ok().map(|n| n.get()));
    if let Some(c) = cores {
        hw.insert("cores".into(), json!(c));
    }
    let memory = std::fs::read_to_string("/proc/meminfo").ok().and_then(|t| parse_meminfo(&t));
    if let Some(gb) = memory {
        hw.insert("memory_gb".into(), json!(gb));
    }
    hw.insert("os".into(), std::env::consts::OS.into());
    hw.insert("arch".into(), std::env::consts::ARCH.into());
    Value::Object(hw)
}

#[cfg(target_os = "macos")]
fn macos_cpu() -> Option<String> {
    let out = std::process::Command::new("sysctl").args(["-n", "machdep.cpu.brand_string"]).output().ok()?;
    let s = String::from_utf8_lossy(&out.stdout).trim().to_owned();
    (out.status.success() && !s.is_empty()).then_some(s)
}

#[cfg(not(target_os = "macos"))]
fn macos_cpu() -> Option<String> {
    None
}

#[derive(Debug, Default, PartialEq)]
struct CpuInfo {
    model: Option<String>,
    mhz: Option<f64>,
    processors: usize,
}

/// /proc/cpuinfo: the first processor's model name and MHz, and the number of processors.
fn parse_cpuinfo(text: &str) -> CpuInfo {
    let mut info = CpuInfo::default();
    // x86 says "model name"; other architectures name their CPU otherwise.
    let mut fallback = None;
    for line in text.lines() {
        let Some((key, value)) = line.split_once(':') else { continue };
        let (key, value) = (key.trim(), value.trim());
        match key {
            "processor" => info.processors += 1,
            "model name" if info.model.is_none() && !value.is_empty() => info.model = Some(value.to_owned()),
            "Hardware" | "Model" | "cpu model" | "uarch" | "cpu" if fallback.is_none() && !value.is_empty() => {
                fallback = Some(value.to_owned());
            }
            "cpu MHz" if info.mhz.is_none() => info.mhz = value.parse().ok().filter(|m: &f64| m.is_finite()),
            _ => {}
        }
    }
    info.model = info.model.or(fallback);
    info
}

/// /proc/meminfo: MemTotal in GiB, to a tenth.
fn parse_meminfo(text: &str) -> Option<f64> {
    let line = text.lines().find_map(|l| l.strip_prefix("MemTotal:"))?;
    let kib: f64 = line.trim().strip_suffix("kB")?.trim().parse().ok()?;
    Some((kib / (1024.0 * 1024.0) * 10.0).round() / 10.0)
}

/// Downloads the suite's first problem and times the reference solver on it.
pub(super) async fn reference(client: &reqwest::Client, base: &str, slug: &str, say: &Say) -> Result<f64, Failure> {
    let what = format!("downloading problem {slug}");
    let url = format!("{base}/api/v1/datasets/{slug}/problem");
    let r = client.get(&url).timeout(Duration::from_secs(600)).send().await.map_err(|e| network(&what, &e))?;
    let bytes = check(r, &what).await?.bytes().await.map_err(|e| network(&what, &e))?;
    eprintln!("measuring the reference time on {slug} ...");
    let name = format!("{slug}.g2o");
    let report = tokio::task::spawn_blocking(move || {
        let problem = mapbench_evaluator::read_problem(&name, &bytes, Some(Format::G2o))
            .map_err(|e| Failure::Internal(format!("the server's problem {name} does not parse: {e}")))?;
        Ok::<_, Failure>(solve(&problem, &reference_options()).report)
    })
    .await
    .map_err(|e| Failure::Internal(format!("the reference solver ended abnormally: {e}")))??;
    say.line(&format!(
        "reference seconds: {:.6} (the reference solver, {}, {} iterations on {slug}, on this machine)",
        report.seconds,
        report.method.name(),
        report.iterations
    ));
    Ok(report.seconds)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpuinfo_gives_the_model_the_mhz_and_the_processors() {
        let text = "processor\t: 0\nvendor_id\t: GenuineIntel\nmodel name\t: Intel(R) Xeon(R) CPU @ 2.60GHz\n\
                    cpu MHz\t\t: 2600.000\n\nprocessor\t: 1\nmodel name\t: Intel(R) Xeon(R) CPU @ 2.60GHz\n\
                    cpu MHz\t\t: 2599.998\n";
        assert_eq!(
            parse_cpuinfo(text),
            CpuInfo { model: Some("Intel(R) Xeon(R) CPU @ 2.60GHz".into()), mhz: Some(2600.0), processors: 2 }
        );
        // An ARM board names its hardware, not a model.
        let arm =
            "processor\t: 0\nBogoMIPS\t: 48.00\n\nprocessor\t: 1\n\nHardware\t: BCM2835\nModel\t: Raspberry Pi 4\n";
        assert_eq!(parse_cpuinfo(arm), CpuInfo { model: Some("BCM2835".into()), mhz: None, processors: 2 });
        assert_eq!(parse_cpuinfo(""), CpuInfo::default());
    }

    #[test]
    fn meminfo_gives_gibibytes() {
        assert_eq!(parse_meminfo("MemTotal:       24536428 kB\nMemFree: 1 kB\n"), Some(23.4));
        assert_eq!(parse_meminfo("MemFree: 1 kB\n"), None);
    }
}
