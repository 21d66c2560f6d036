//! Damaged files never panic the importer: random byte flips, insertions and cuts of a valid
//! MCAP and CSV log give either a log (with warnings) or an error naming the file.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn mutate(rng: &mut ChaCha8Rng, bytes: &[u8]) -> Vec<u8> {
    let mut b = bytes.to_vec();
    for _ in 0..rng.random_range(1..6) {
        if b.is_empty() {
            break;
        }
        let i = rng.random_range(0..b.len());
        match rng.random_range(0..4) {
            0 => b[i] = rng.random(),
            1 => b[i] ^= 1 << rng.random_range(0..8),
            2 => b.truncate(i),
            _ => {
                let junk: Vec<u8> = (0..rng.random_range(1..16)).map(|_| rng.random()).collect();
                b.splice(i..i, junk);
            }
        }
    }
    b
}

fn check_never_panics(original: &[u8], name: &str, rounds: usize) {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(name);
    let mut rng = ChaCha8Rng::seed_from_u64(2016);
    let (mut ok, mut err) = (0, 0);
    for _ in 0..rounds {
        std::fs::write(&path, mutate(&mut rng, original)).unwrap();
        match gradcal::log::import(&path) {
            Ok(log) => {
                assert_eq!(log.t_s.len(), log.b_nt.len());
                assert!(
                    log.b_nt
                        .iter()
                        .all(|b| b.as_flattened().iter().all(|v| v.is_finite()))
                );
                ok += 1;
            }
            Err(e) => {
                assert!(e.to_string().contains(name), "{e}");
                err += 1;
            }
        }
    }
    println!("{name}: {ok} imported, {err} refused");
    assert!(ok > 0 && err > 0);
}

#[test]
fn damaged_mcap_files_never_panic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("small.mcap");
    let mut s = gradcal::sim::Settings::new(gradcal::sim::Kind::Ground, 3);
    s.duration_s = 30.0;
    gradcal::sim::write(&s, &path).unwrap();
    check_never_panics(&std::fs::read(&path).unwrap(), "damaged.mcap", 300);
}

#[test]
fn damaged_csv_files_never_panic() {
    let text = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/python/python_written.csv"
    ))
    .unwrap();
    check_never_panics(&text[..20_000], "damaged.csv", 300);
}

#[test]
fn hostile_coefficient_files_are_refused_without_panic() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("c.json");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_gradcal"))
        .args(["--batch", "--stage1-only", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success());
    let good = std::fs::read_to_string(&out).unwrap();
    let edits: [(&str, &str); 8] = [
        ("\"window\": 7", "\"window\": 1000000001"),
        ("\"window\": 7", "\"window\": -7"),
        ("\"polyorder\": 3", "\"polyorder\": 60"),
        ("\"polyorder\": 3", "\"polyorder\": 0"),
        ("\"sample_rate_hz\": ", "\"sample_rate_hz\": -"),
        ("\"baseline_m\": 0.1", "\"baseline_m\": 0"),
        ("\"scale\": 1.0", "\"scale\": 1e999"),
        (
            "\"format\": \"gradcal.coefficients\"",
            "\"format\": \"other\"",
        ),
    ];
    for (from, to) in edits {
        assert!(good.contains(from), "{from} not in the file");
        let bad = good.replacen(from, to, 1);
        match gradcal::coefficients::CoefficientFile::from_slice(bad.as_bytes(), "hostile.json") {
            Ok(file) => {
                // Whatever validates must also build a corrector.
                gradcal::coefficients::apply::Corrector::new(&file).expect("a valid file corrects");
            }
            Err(e) => assert!(e.to_string().contains("hostile.json"), "{e}"),
        }
    }
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..200 {
        let bytes = mutate(&mut rng, good.as_bytes());
        if let Ok(file) = gradcal::coefficients::CoefficientFile::from_slice(&bytes, "m.json") {
            gradcal::coefficients::apply::Corrector::new(&file).expect("a valid file corrects");
        }
    }
}
