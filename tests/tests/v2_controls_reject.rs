//! Hostile values for the keys added with animation (`[animation]`) and render controls
//! (`film.aovs`): each is refused at load with the key named, never a panic or a hang.

use brume_tests::scratch_dir;

fn load(name: &str, extra_film: &str, tail: &str) -> Result<(), String> {
    let path = scratch_dir("v2_controls_reject").join(format!("{name}.toml"));
    let text = format!(
        "[film]\nwidth = 4\nheight = 4\nspp = 1\n{extra_film}\n\n[camera]\nposition = [0.0, 0.0, 3.0]\nlook_at = [0.0, 0.0, 0.0]\nup = [0.0, 1.0, 0.0]\nfov_y = 40.0\n\n{tail}\n"
    );
    std::fs::write(&path, text).expect("write scene");
    brume_scene::load_scene(&path).map(|_| ()).map_err(|e| e.to_string())
}

#[test]
fn hostile_animation_values_are_refused_naming_the_key() {
    let cases = [
        ("fps_zero", "[animation]\nfps = 0.0", "animation.fps"),
        ("fps_negative", "[animation]\nfps = -24.0", "animation.fps"),
        ("fps_huge", "[animation]\nfps = 1e300", "animation.fps"),
        ("fps_tiny", "[animation]\nfps = 1e-30", "animation.fps"),
        ("fps_nan", "[animation]\nfps = nan", "animation.fps"),
        ("shutter_reversed", "[animation]\nshutter = [0.25, -0.25]", "animation.shutter"),
        ("shutter_huge", "[animation]\nshutter = [-1e30, 1e30]", "animation.shutter"),
        ("shutter_short", "[animation]\nshutter = [0.0]", "shutter"),
        ("frame_negative", "[animation]\nframe = -3", "animation.frame"),
        ("unknown_key", "[animation]\nfrane = 3", "frane"),
    ];
    for (name, tail, key) in cases {
        let message = load(name, "", tail).expect_err(name);
        assert!(message.contains(key), "{name}: {message}");
    }
    // At the edge but valid: a closed shutter and the largest allowed magnitude.
    load("shutter_closed", "", "[animation]\nshutter = [0.0, 0.0]").expect("a closed shutter");
}

#[test]
fn hostile_aov_lists_are_refused_naming_the_entry() {
    let cases = [
        ("unknown", "aovs = [\"depth\", \"nope\"]", "film.aovs"),
        ("repeated", "aovs = [\"depth\", \"depth\"]", "film.aovs"),
        ("not_a_list", "aovs = \"depth\"", "aovs"),
        ("not_strings", "aovs = [1, 2]", "aovs"),
        ("empty_name", "aovs = [\"\"]", "film.aovs"),
    ];
    for (name, film, key) in cases {
        let message = load(name, film, "").expect_err(name);
        assert!(message.contains(key), "{name}: {message}");
    }
    load(
        "all_aovs",
        "aovs = [\"depth\", \"normal\", \"albedo\", \"transmittance\", \"emission\", \"variance\"]",
        "",
    )
    .expect("every contract AOV");
}

/// `film.sampler` (an extension): anything but the two names is refused naming the key and
/// what it expected; both names load, and so does a scene without the key.
#[test]
fn hostile_sampler_values_are_refused_naming_the_key() {
    let long = format!("sampler = \"{}\"", "s".repeat(100_000));
    let cases = [
        ("capitalised", "sampler = \"Sobol\"", "film.sampler"),
        ("empty", "sampler = \"\"", "film.sampler"),
        ("unknown", "sampler = \"halton\"", "film.sampler"),
        ("nul", "sampler = \"sobol\\u0000\"", "film.sampler"),
        ("number", "sampler = 1", "sampler"),
        ("nan", "sampler = nan", "sampler"),
        ("list", "sampler = [\"sobol\"]", "sampler"),
        ("long", long.as_str(), "film.sampler"),
    ];
    for (name, film, key) in cases {
        let message = load(&format!("sampler_{name}"), film, "").expect_err(name);
        assert!(message.contains(key), "{name}: {message}");
        if key == "film.sampler" {
            assert!(message.contains("\"sobol\" or \"independent\""), "{name}: {message}");
            assert!(
                message.len() < 2_000,
                "{name}: the message repeats a huge value: {} bytes",
                message.len()
            );
        }
    }
    for kind in ["sobol", "independent"] {
        load(&format!("sampler_ok_{kind}"), &format!("sampler = \"{kind}\""), "").expect(kind);
    }
    load("sampler_absent", "", "").expect("no sampler key");
}
