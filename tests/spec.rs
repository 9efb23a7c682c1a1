//! `format-spec/` run as written. `lsb-v1.md`: its worked example (§9)
//! must be what the writer makes, byte for byte, and its reference reader
//! (appendix B, Python) must read real files, agree with ours and make the
//! spec's own claims true. `scene-ron.md`: its annotated example must be
//! the bundled default scene, and its animation example must parse. The
//! specs stay descriptions a reader can be built from, not memories of one.

mod common;

use std::path::Path;
use std::process::Command;

use common::bake_bytes;
use linespace::format::Asset;
use linespace::mesh::generate;

const SPEC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/format-spec/lsb-v1.md");
const LSBAKE: &str = env!("CARGO_BIN_EXE_lsbake");

fn spec() -> String {
    std::fs::read_to_string(SPEC).unwrap()
}

/// The text between the first `start` after `after` and the next `end`.
fn between<'a>(text: &'a str, after: &str, start: &str, end: &str) -> &'a str {
    let from = text
        .find(after)
        .unwrap_or_else(|| panic!("the spec lacks {after:?}"));
    let rest = &text[from..];
    let s = rest
        .find(start)
        .unwrap_or_else(|| panic!("no {start:?} after {after:?}"))
        + start.len();
    let e = rest[s..]
        .find(end)
        .unwrap_or_else(|| panic!("no {end:?} after {after:?}"));
    &rest[s..s + e]
}

/// §9's mesh baked as §9 says, in `dir`.
fn worked_example(dir: &Path) -> std::path::PathBuf {
    let spec = spec();
    let obj = between(
        &spec,
        "## 9. Worked example",
        "cat > /tmp/x.obj <<'EOF'\n",
        "EOF\n",
    );
    std::fs::write(dir.join("x.obj"), obj).unwrap();
    // The spec's own command line, in `dir` instead of /tmp.
    let line = between(
        &spec,
        "## 9. Worked example",
        "target/release/lsbake /tmp/x.obj",
        "\n",
    );
    let args: Vec<String> = format!("/tmp/x.obj{line}")
        .split_whitespace()
        .map(|a| a.replace("/tmp/", ""))
        .collect();
    succeeded(Command::new(LSBAKE).args(&args).arg("-q").current_dir(dir));
    dir.join("x.lsb")
}

/// `cmd`'s output, which must be a success.
fn succeeded(cmd: &mut Command) -> std::process::Output {
    let out = cmd.output().unwrap();
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

#[test]
fn the_worked_example_is_what_the_writer_writes() {
    let spec = spec();
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(worked_example(dir.path())).unwrap();
    // The spec's `xxd` dump, read back into bytes.
    let dump = between(&spec, "The file is 652 bytes:", "```\n", "```");
    let mut want = Vec::new();
    for line in dump.lines() {
        let (at, rest) = line.split_once(": ").unwrap();
        assert_eq!(usize::from_str_radix(at, 16).unwrap(), want.len(), "{line}");
        for group in rest[..39.min(rest.len())].split_whitespace() {
            for k in (0..group.len()).step_by(2) {
                want.push(u8::from_str_radix(&group[k..k + 2], 16).unwrap());
            }
        }
    }
    assert_eq!(want.len(), 652);
    if let Some(i) = (0..want.len()).find(|&i| bytes.get(i) != Some(&want[i])) {
        panic!("the writer's byte {i:#x} differs from §9's dump");
    }
    assert_eq!(bytes.len(), want.len());
    // `lsbake info` prints what §9 shows (but for the path and timing).
    let info = succeeded(
        Command::new(LSBAKE)
            .args(["info", "x.lsb"])
            .current_dir(dir.path()),
    );
    let got = String::from_utf8(info.stdout).unwrap();
    let shown = between(&spec, "`lsbake info` prints", "```\n", "```");
    let got: Vec<&str> = got.lines().filter(|l| !l.contains("opened in")).collect();
    let shown: Vec<String> = shown
        .lines()
        .map(|l| l.replace("/tmp/x.lsb", "x.lsb"))
        .collect();
    assert_eq!(got, shown);
}

/// Python 3, or `None` (with a note) where this machine has none; CI
/// (`CI=true`) installs it, so there a missing one fails.
fn python() -> Option<&'static str> {
    if Command::new("python3")
        .arg("--version")
        .output()
        .is_ok_and(|o| o.status.success())
    {
        return Some("python3");
    }
    assert!(
        std::env::var("CI").as_deref() != Ok("true"),
        "CI needs python3 to run the spec's reference reader"
    );
    linespace::test_skipped("the spec's reference reader: no python3 here");
    None
}

#[test]
fn the_reference_reader_reads_what_we_write() {
    let Some(python) = python() else {
        return;
    };
    let spec = spec();
    let reader = between(&spec, "## B. Reference reader", "```python\n", "```");
    // The claims the spec makes of §9's file, as the Python it writes them in.
    let claims: Vec<&str> = between(
        &spec,
        "## B. Reference reader",
        "With the file of §9:",
        "and for every node",
    )
    .split('`')
    .skip(1)
    .step_by(2)
    .collect();
    assert_eq!(claims.len(), 4, "{claims:?}");
    let driver = format!(
        r#"{reader}
import sys
def check(path, claims):
    h, a = open_lsb(path)
    for c in claims:
        assert eval(c), c
    n, rows = h['n'], {{}}
    for node in range(h['inner_nodes']):
        want = set()
        for c in range(n ** 3):
            if child(h, a, node, c) is not None:
                if c not in rows: rows[c] = mask_row(n, c)
                want |= rows[c]
        for s in range(15 * n ** 4):
            assert (s in want) == bool(a['shafts'][node * h['ws'] + (s >> 5)] >> (s & 31) & 1), (node, s)
    sums = ' '.join('%s=%d:%d' % (k, len(a[k]), sum(a[k]) if k != 'triangles' else 0) for k in NAMES)
    print(h['n'], h['depth'], h['triangle_count'], h['inner_nodes'], h['leaves'], h['leaf_refs'], sums)
check(sys.argv[1], {claims:?})
for p in sys.argv[2:]:
    check(p, [])
"#
    );
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("reader.py");
    std::fs::write(&script, driver).unwrap();
    let example = worked_example(dir.path());
    let golden = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/golden-v1.lsb");
    // A deeper tree than either: n 4, depth 2 over a sphere.
    let sphere = dir.path().join("s.lsb");
    std::fs::write(&sphere, bake_bytes(&generate::icosphere(2), 4, 2)).unwrap();
    let files = [&example, &golden, &sphere];
    let out = succeeded(Command::new(python).arg(&script).args(files));
    let got = String::from_utf8(out.stdout).unwrap();
    let got: Vec<&str> = got.lines().collect();
    assert_eq!(got.len(), files.len());
    for (line, path) in got.iter().zip(files) {
        let asset = Asset::open(path).unwrap();
        let (h, v) = (asset.header(), asset.view());
        let sum = |xs: &[u32]| xs.iter().map(|&x| u64::from(x)).sum::<u64>();
        let occ: Vec<u32> = v
            .occupancy()
            .iter()
            .flat_map(|w| [w.bits, w.rank])
            .collect();
        let want = format!(
            "{} {} {} {} {} {} children={}:{} occupancy={}:{} shafts={}:{} leaf_offsets={}:{} \
             leaf_tris={}:{} triangles={}:0",
            h.n,
            h.depth,
            h.triangle_count,
            h.inner_nodes,
            h.leaves,
            h.leaf_refs,
            v.children().len(),
            sum(v.children()),
            occ.len(),
            sum(&occ),
            v.shafts().len(),
            sum(v.shafts()),
            v.leaf_offsets().len(),
            sum(v.leaf_offsets()),
            v.leaf_tris().len(),
            sum(v.leaf_tris()),
            9 * v.triangles().len(),
        );
        assert_eq!(*line, want, "{}", path.display());
    }
}

const SCENE_SPEC: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/format-spec/scene-ron.md");

#[test]
fn the_scene_examples_parse_as_the_spec_says() {
    use linespace::scene::desc::SceneDesc;
    let spec = std::fs::read_to_string(SCENE_SPEC).unwrap();
    let parse = |text: &str| {
        SceneDesc::parse(text, Path::new("example.ron")).unwrap_or_else(|e| panic!("{e}\n{text}"))
    };
    let annotated = between(&spec, "## 2. Annotated example", "```ron\n", "```");
    let default =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/default.ron"))
            .unwrap();
    assert_eq!(
        format!("{:?}", parse(annotated)),
        format!("{:?}", parse(&default)),
        "§2's example is not scenes/default.ron"
    );
    let animated = between(
        &spec,
        "An animated instance, for comparison",
        "```ron\n",
        "```",
    );
    let scene = format!(
        "Scene(camera: (eye: (0, 0, 5), target: (0, 0, 0), fov: 40, width: 8, height: 8), \
         meshes: {{\"knot\": (path: \"k.obj\"), \"sphere\": (path: \"s.obj\")}},\n{animated})"
    );
    let desc = parse(&scene);
    assert_eq!(desc.instances.len(), 3);
    assert_eq!(desc.frames, 10);
}
