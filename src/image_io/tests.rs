//! Tests of [`super`].

use super::*;

#[test]
fn sixteen_bit_round_trip_is_exact_to_quantisation() {
    let dir = tempfile::tempdir().unwrap();
    let mut img = LinearImage::new(5, 3);
    for (i, x) in img.data.iter_mut().enumerate() {
        *x = i as f32 / 45.0;
    }
    for name in ["a.png", "a.tif", "a.ppm"] {
        let p = dir.path().join(name);
        save_linear(&p, &img).unwrap();
        let back = load(&p, Transfer::Auto).unwrap();
        for (a, b) in img.data.iter().zip(&back.data) {
            assert!((a - b).abs() <= 0.5 / 65535.0 + 1e-7, "{name}: {a} vs {b}");
        }
    }
    let p = dir.path().join("a.exr");
    save_linear(&p, &img).unwrap();
    assert_eq!(load(&p, Transfer::Auto).unwrap().data, img.data);
}

#[test]
fn eight_bit_is_srgb_decoded_unless_told() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("g.png");
    image::RgbImage::from_pixel(2, 2, image::Rgb([128, 128, 128])).save(&p).unwrap();
    let auto = load(&p, Transfer::Auto).unwrap();
    assert!((auto.data[0] - crate::base::transfer::srgb_decode(128.0 / 255.0)).abs() < 1e-6);
    let lin = load(&p, Transfer::Linear).unwrap();
    assert!((lin.data[0] - 128.0 / 255.0).abs() < 1e-6);
}

#[test]
fn truncated_and_missing_files_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("t.png");
    save_linear(&p, &LinearImage::new(40, 40)).unwrap();
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let err = load(&p, Transfer::Auto).unwrap_err().to_string();
    assert!(err.contains("t.png"), "{err}");
    let err = load(&dir.path().join("none.png"), Transfer::Auto).unwrap_err().to_string();
    assert!(err.contains("none.png"), "{err}");
}

#[test]
fn nan_pixels_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("n.exr");
    let mut img = LinearImage::new(4, 4);
    img.set(2, 1, [f32::NAN, 0.0, 0.0]);
    save_linear(&p, &img).unwrap();
    match load(&p, Transfer::Auto) {
        Err(ImageIoError::NonFinite { x: 2, y: 1, .. }) => {}
        other => panic!("expected NonFinite at (2, 1), got {other:?}"),
    }
}

fn jpeg_bytes() -> Vec<u8> {
    let mut img = image::RgbImage::new(48, 32);
    for (x, y, p) in img.enumerate_pixels_mut() {
        *p = image::Rgb([(x * 5) as u8, (y * 7) as u8, ((x + y) * 3) as u8]);
    }
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Jpeg).unwrap();
    out.into_inner()
}

#[test]
fn a_truncated_jpeg_is_refused_and_a_whole_one_loads() {
    let dir = tempfile::tempdir().unwrap();
    let bytes = jpeg_bytes();
    assert!(jpeg_complete(&bytes));
    let whole = dir.path().join("whole.jpg");
    std::fs::write(&whole, &bytes).unwrap();
    assert_eq!(load(&whole, Transfer::Auto).unwrap().width, 48);
    // Bytes after the end-of-image marker (some cameras append data) do not matter.
    let mut trailing = bytes.clone();
    trailing.extend_from_slice(b"appended");
    assert!(jpeg_complete(&trailing));
    for keep in [bytes.len() * 6 / 10, bytes.len() - 2, bytes.len() / 5] {
        let cut = dir.path().join("cut.jpg");
        std::fs::write(&cut, &bytes[..keep]).unwrap();
        let err = load(&cut, Transfer::Auto).unwrap_err();
        assert!(err.to_string().contains("cut.jpg"), "{err}");
        assert!(!jpeg_complete(&bytes[..keep]), "cut at {keep} of {}", bytes.len());
    }
}

#[test]
fn a_frame_of_another_size_is_refused_from_its_header() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("f.png");
    save_linear(&p, &LinearImage::new(40, 30)).unwrap();
    match load_sized(&p, Transfer::Auto, Some((400, 300))) {
        Err(ImageIoError::WrongSize { width: 40, height: 30, want_w: 400, want_h: 300, .. }) => {}
        other => panic!("expected WrongSize, got {other:?}"),
    }
    assert_eq!(load_sized(&p, Transfer::Auto, Some((40, 30))).unwrap().height, 30);
}

#[test]
fn tga_as_photometric_stereo_sets_ship_it_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("ps.tga");
    image::RgbImage::from_fn(6, 4, |x, _| image::Rgb([(x * 40) as u8, 10, 200])).save(&p).unwrap();
    let img = load(&p, Transfer::Linear).unwrap();
    assert_eq!((img.width, img.height), (6, 4));
    assert!((img.pixel(2, 1)[0] - 80.0 / 255.0).abs() < 1e-6);
}

#[test]
fn an_eight_bit_file_is_told_from_a_deep_one_by_its_header() {
    let dir = tempfile::tempdir().unwrap();
    let (ldr, deep, hdr) = (dir.path().join("a.png"), dir.path().join("b.png"), dir.path().join("c.exr"));
    image::RgbImage::new(4, 4).save(&ldr).unwrap();
    save_linear(&deep, &LinearImage::new(4, 4)).unwrap();
    save_linear(&hdr, &LinearImage::new(4, 4)).unwrap();
    assert!(is_eight_bit_file(&ldr));
    assert!(!is_eight_bit_file(&deep) && !is_eight_bit_file(&hdr));
    assert!(!is_eight_bit_file(&dir.path().join("none.png")));
}

#[test]
fn every_writable_extension_is_written_and_no_other() {
    let dir = tempfile::tempdir().unwrap();
    for ext in WRITABLE {
        let p = dir.path().join(format!("w.{ext}"));
        assert!(writable(&p));
        save_linear(&p, &LinearImage::new(4, 3)).unwrap_or_else(|e| panic!("{ext}: {e}"));
    }
    let bmp = dir.path().join("w.bmp");
    assert!(!writable(&bmp));
    assert!(matches!(save_linear(&bmp, &LinearImage::new(4, 3)), Err(ImageIoError::UnknownExtension { .. })));
}
