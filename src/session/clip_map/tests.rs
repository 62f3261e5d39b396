use super::*;

fn value(pixel: u32) -> impl Fn(usize, usize) -> f32 {
    move |i, c| (pixel as f32 * 0.01 + i as f32 * 0.1 + c as f32 * 0.03).sin()
}

fn write(dir: &Path, n: usize) -> ClipMeta {
    let mut w = ClipWriter::create(&dir.join(FILE), n, 1000).unwrap();
    w.push(3, &[(1, 0b001)], value(3)).unwrap();
    w.push(17, &[(0, 0b111), (4, 0b010)], value(17)).unwrap();
    w.push(999, &[(2, 0b100), (3, 0b011), (4, 0b101)], value(999)).unwrap();
    w.finish().unwrap()
}

#[test]
fn entries_read_back_in_order_within_half_a_step() {
    let tmp = tempfile::tempdir().unwrap();
    let meta = write(tmp.path(), 5);
    assert_eq!((meta.pixels, meta.clipped_samples), (3, 6));
    assert!((meta.fraction() - 0.003).abs() < 1e-12 && (meta.mean_captures() - 2.0).abs() < 1e-12);
    let mut r = ClipReader::open(tmp.path(), meta, 5).unwrap();
    let mut seen = Vec::new();
    r.until(17, |e| seen.push(e.clone())).unwrap();
    assert_eq!(seen.len(), 1, "only pixels before 17");
    r.until(1000, |e| seen.push(e.clone())).unwrap();
    assert_eq!(seen.iter().map(|e| e.pixel).collect::<Vec<_>>(), vec![3, 17, 999]);
    assert_eq!(seen[2].clipped, vec![2, 3, 4]);
    assert_eq!(seen[2].channels, vec![0b100, 0b011, 0b101]);
    for e in &seen {
        for i in 0..5 {
            for c in 0..3 {
                let want = value(e.pixel)(i, c);
                assert!((e.values[c * 5 + i] - want).abs() <= e.scale[c] * 0.5 + 1e-7, "{} {i} {c}", e.pixel);
            }
        }
    }
    r.finish().unwrap();
}

#[test]
fn records_built_apart_append_to_the_file_pushes_write() {
    let tmp = tempfile::tempdir().unwrap();
    let meta = write(tmp.path(), 5);
    let pushed = std::fs::read(tmp.path().join(FILE)).unwrap();
    let other = tmp.path().join("appended.bin");
    let mut w = ClipWriter::create(&other, 5, 1000).unwrap();
    let (mut a, mut b) = (ClipRecords::new(5), ClipRecords::new(5));
    a.push(3, &[(1, 0b001)], value(3));
    a.push(17, &[(0, 0b111), (4, 0b010)], value(17));
    b.push(999, &[(2, 0b100), (3, 0b011), (4, 0b101)], value(999));
    w.append(&a).unwrap();
    w.append(&ClipRecords::new(5)).unwrap();
    w.append(&b).unwrap();
    assert_eq!(w.finish().unwrap(), meta);
    assert_eq!(std::fs::read(&other).unwrap(), pushed);
    // Out of order across appends is refused.
    let mut w = ClipWriter::create(&other, 5, 1000).unwrap();
    w.append(&b).unwrap();
    let late = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| w.append(&a)));
    assert!(late.is_err(), "pixel 3 after 999");
}

#[test]
fn damage_and_a_wrong_capture_count_are_caught() {
    let tmp = tempfile::tempdir().unwrap();
    let meta = write(tmp.path(), 5);
    assert!(ClipReader::open(tmp.path(), meta, 6).is_err(), "n differs");
    let path = tmp.path().join(FILE);
    let mut bytes = std::fs::read(&path).unwrap();
    let last = bytes.len() - 3;
    bytes[last] ^= 0x40;
    std::fs::write(&path, &bytes).unwrap();
    let r = ClipReader::open(tmp.path(), meta, 5).unwrap();
    assert_eq!(r.finish().unwrap_err().why, "checksum mismatch");
    bytes.truncate(bytes.len() - 10);
    std::fs::write(&path, &bytes).unwrap();
    let r = ClipReader::open(tmp.path(), meta, 5).unwrap();
    assert_eq!(r.finish().unwrap_err().why, "shorter than its meta says");
}
