//! Pictures of a job's grasps from the real server: the PNG is the one the library draws for
//! the same scene and shows the hand's and the object's colours where the scene puts them;
//! the GLB reads back with the `gltf` crate, one named node per link; the report page loads
//! in Debian's headless Chromium (driven over WebDriver) with no console errors, every
//! thumbnail decoded, and a screenshot that is not blank. Without Chromium the browser part
//! is skipped with a note, unless `HOLDFAST_REQUIRE_CHROMIUM=1` (CI installs it).

mod service_common;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use holdfast::hand::{HandLoadOptions, HandModel};
use holdfast::jobs::shown_grasps;
use holdfast::mesh::ObjectModel;
use holdfast::render::raster::{self, View};
use holdfast::render::{MeshRole, Scene};
use serde_json::{Value, json};
use service_common::{Server, fixture};

/// Whether `pixel` is a shade of `base` (the rasterizer scales colours by lighting).
fn is_shade_of(pixel: [u8; 3], base: [u8; 3]) -> bool {
    let norm = |c: [u8; 3]| {
        let v = c.map(f64::from);
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        v.map(|x| x / n.max(1e-9))
    };
    let (p, b) = (norm(pixel), norm(base));
    (0..3).all(|i| (p[i] - b[i]).abs() < 0.06) && pixel != [255, 255, 255]
}

fn decode_png(bytes: &[u8]) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buffer = vec![0; reader.output_buffer_size().expect("a size")];
    let info = reader.next_frame(&mut buffer).expect("a frame");
    assert_eq!(info.color_type, png::ColorType::Rgb, "8-bit RGB");
    buffer.truncate(info.buffer_size());
    (info.width, info.height, buffer)
}

fn pixel(rgb: &[u8], width: u32, x: f64, y: f64) -> [u8; 3] {
    let i = 3 * (y as usize * width as usize + x as usize);
    [rgb[i], rgb[i + 1], rgb[i + 2]]
}

/// A finished `synthesize_and_validate` job of the parallel jaw on the box.
fn jaw_job(server: &Server) -> (String, Value) {
    let id = server.submit(
        &json!({"kind": "synthesize_and_validate", "hand": "parallel_jaw",
        "object": "box", "count": 4, "seed": 0}),
    );
    server.wait_for(&id, &["succeeded"], Duration::from_secs(300));
    let result = server.get(&format!("/v1/jobs/{id}/result")).json();
    (id, result)
}

#[test]
fn grasp_pictures_and_the_report_page() {
    let dir = tempfile::tempdir().unwrap();
    let server = Server::start(dir.path(), &[]);
    let (id, result) = jaw_job(&server);
    let shown = shown_grasps(&result, &[]).unwrap();
    assert_eq!(shown.len(), 4);
    let validated = shown
        .iter()
        .position(|s| s.success.is_some())
        .expect("one validated");

    // The PNG: the library's picture of the same scene, byte for byte.
    let hand = HandModel::load(
        fixture("hands/parallel_jaw.urdf"),
        &HandLoadOptions::default(),
    )
    .unwrap();
    let object = ObjectModel::load(&fixture("objects/box.stl")).unwrap();
    let grasp = &shown[validated];
    let scene = Scene::of_grasp(&hand, &object, &grasp.grasp, grasp.measured()).unwrap();
    assert!(!scene.contacts.is_empty() || grasp.contacts.is_empty());
    let (status, content_type, png) =
        server.get_bytes(&format!("/v1/jobs/{id}/grasps/{validated}.png?tile=128"));
    assert_eq!(status, 200);
    assert_eq!(content_type, "image/png");
    assert_eq!(png, raster::render_png(&scene, 128).unwrap());
    // Its pixels: the object's colour at the object's centre and the hand's at a link's
    // centre, in views where nothing else is nearer the camera there.
    let (width, height, rgb) = decode_png(&png);
    assert!(width >= 256 && height >= 256, "{width}×{height}");
    let object_views = View::ALL
        .iter()
        .filter(|&&view| {
            let (x, y) = raster::project(&scene, 128, view, &scene.object_center);
            is_shade_of(pixel(&rgb, width, x, y), MeshRole::Object.color())
        })
        .count();
    assert!(
        object_views >= 2,
        "object seen at its centre in {object_views} views"
    );
    let hand_seen = scene
        .meshes
        .iter()
        .filter(|m| m.role == MeshRole::HandLink)
        .any(|link| {
            let n = link.vertices.len() as f64;
            let centre = link
                .world_vertices()
                .fold(nalgebra::Point3::origin(), |acc, v| acc + v.coords / n);
            View::ALL.iter().any(|&view| {
                let (x, y) = raster::project(&scene, 128, view, &centre);
                is_shade_of(pixel(&rgb, width, x, y), MeshRole::HandLink.color())
            })
        });
    assert!(
        hand_seen,
        "no hand link shows the hand's colour at its centre"
    );
    assert_eq!(pixel(&rgb, width, 1.0, 1.0), [255, 255, 255], "background");

    // The GLB: one node per link with shapes, the object, one per contact arrow.
    let (status, content_type, glb) =
        server.get_bytes(&format!("/v1/jobs/{id}/grasps/{validated}.glb"));
    assert_eq!(status, 200);
    assert_eq!(content_type, "model/gltf-binary");
    let gltf = gltf::Gltf::from_slice(&glb).expect("a glTF");
    let names: Vec<String> = gltf
        .nodes()
        .filter_map(|n| n.name().map(str::to_owned))
        .collect();
    for mesh in &scene.meshes {
        assert!(names.contains(&mesh.name), "{} not in {names:?}", mesh.name);
    }
    assert!(names.contains(&"object".to_owned()));

    // Bad requests: unknown index, unknown type, absurd tile, another job's id.
    for (path, status) in [
        (format!("/v1/jobs/{id}/grasps/4.png"), 404),
        (format!("/v1/jobs/{id}/grasps/0.jpg"), 404),
        (format!("/v1/jobs/{id}/grasps/x.png"), 404),
        (format!("/v1/jobs/{id}/grasps/0.png?tile=100000"), 422),
        ("/v1/jobs/nope/grasps/0.png".to_owned(), 404),
        ("/v1/jobs/nope/report".to_owned(), 404),
    ] {
        server.get(&path).problem(status);
    }

    // The report page.
    let page = server.get(&format!("/v1/jobs/{id}/report"));
    assert_eq!(page.status, 200);
    assert_eq!(page.content_type, "text/html; charset=utf-8");
    assert_eq!(page.body.matches("<img class=\"thumbnail\"").count(), 4);
    assert!(!page.body.contains("<script"), "no scripts");
    for needle in [
        "parallel_jaw",
        "box",
        "grasp 3",
        "trial",
        "ε (Q1)",
        "squeeze imbalance",
    ] {
        assert!(page.body.contains(needle), "{needle}");
    }
    in_chromium(&server.url(&format!("/v1/jobs/{id}/report")), 4);
    server.assert_healthy();
}

/// A running `chromedriver` and its base URL.
struct Driver {
    child: Child,
    base: String,
    agent: ureq::Agent,
}

impl Drop for Driver {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Driver {
    fn start() -> Option<Driver> {
        let binary = Path::new("/usr/bin/chromedriver");
        if !binary.exists() || !Path::new("/usr/bin/chromium").exists() {
            assert!(
                std::env::var("HOLDFAST_REQUIRE_CHROMIUM").as_deref() != Ok("1"),
                "HOLDFAST_REQUIRE_CHROMIUM=1 but /usr/bin/chromium or chromedriver is missing"
            );
            eprintln!("note: no Chromium here; the report page was not opened in a browser");
            return None;
        }
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let child = Command::new(binary)
            .arg(format!("--port={port}"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("chromedriver starts");
        let driver = Driver {
            child,
            base: format!("http://127.0.0.1:{port}"),
            agent: service_common::agent(),
        };
        let deadline = Instant::now() + Duration::from_secs(30);
        while driver.call("GET", "/status", None)["value"]["ready"] != true {
            assert!(Instant::now() < deadline, "chromedriver did not get ready");
            std::thread::sleep(Duration::from_millis(100));
        }
        Some(driver)
    }

    fn call(&self, method: &str, path: &str, body: Option<Value>) -> Value {
        let url = format!("{}{path}", self.base);
        let response = match (method, body) {
            ("GET", _) => self.agent.get(&url).call(),
            ("DELETE", _) => self.agent.delete(&url).call(),
            (_, body) => self
                .agent
                .post(&url)
                .header("content-type", "application/json")
                .send(body.unwrap_or(json!({})).to_string()),
        };
        match response {
            Ok(mut r) => r
                .body_mut()
                .with_config()
                .limit(64 << 20)
                .read_to_string()
                .ok()
                .and_then(|text| serde_json::from_str(&text).ok())
                .unwrap_or(Value::Null),
            Err(_) => Value::Null,
        }
    }
}

/// Opens `url` in headless Chromium: no console errors (a page that logs one is seen to be
/// caught first), `images` thumbnails decoded, a screenshot with the object's colour in it.
fn in_chromium(url: &str, images: usize) {
    let Some(driver) = Driver::start() else {
        return;
    };
    let profile = tempfile::tempdir().unwrap();
    let session = driver.call(
        "POST",
        "/session",
        Some(json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:loggingPrefs": {"browser": "ALL"},
            "goog:chromeOptions": {"binary": "/usr/bin/chromium", "args": [
                "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                "--no-first-run", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--window-size=1200,1000",
                format!("--user-data-dir={}", profile.path().display())]}}}})),
    );
    let sid = session["value"]["sessionId"]
        .as_str()
        .unwrap_or_else(|| panic!("no session: {session}"))
        .to_owned();
    let open = |target: &str| {
        driver.call(
            "POST",
            &format!("/session/{sid}/url"),
            Some(json!({"url": target})),
        );
    };
    let errors = || -> Vec<Value> {
        let logs = driver.call(
            "POST",
            &format!("/session/{sid}/se/log"),
            Some(json!({"type": "browser"})),
        );
        logs["value"]
            .as_array()
            .unwrap_or_else(|| panic!("no browser log: {logs}"))
            .iter()
            .filter(|entry| entry["level"] == "SEVERE")
            .cloned()
            .collect()
    };
    // The log is read: a page with an error shows it.
    open("data:text/html,<script>console.error('seen')</script>");
    let seen = errors();
    assert!(
        seen.iter()
            .any(|e| e["message"].as_str().unwrap_or("").contains("seen")),
        "{seen:?}"
    );
    open(url);
    let title = driver.call("GET", &format!("/session/{sid}/title"), None);
    assert!(
        title["value"]
            .as_str()
            .unwrap_or("")
            .starts_with("holdfast job"),
        "{title}"
    );
    let loaded = driver.call(
        "POST",
        &format!("/session/{sid}/execute/sync"),
        Some(
            json!({"script": "return Array.from(document.images).map(i => \
            [i.complete, i.naturalWidth, i.naturalHeight])", "args": []}),
        ),
    );
    let loaded = loaded["value"].as_array().cloned().unwrap_or_default();
    assert_eq!(loaded.len(), images, "{loaded:?}");
    for image in &loaded {
        assert!(image[0] == true && image[1].as_u64() > Some(0), "{image}");
    }
    let console = errors();
    assert!(console.is_empty(), "console errors: {console:?}");
    let shot = driver.call("GET", &format!("/session/{sid}/screenshot"), None);
    use base64::Engine as _;
    let png = base64::engine::general_purpose::STANDARD
        .decode(shot["value"].as_str().expect("a screenshot"))
        .unwrap();
    let decoder = png::Decoder::new(std::io::Cursor::new(&png[..]));
    let mut reader = decoder.read_info().unwrap();
    let mut buffer = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buffer).unwrap();
    let channels = info.color_type.samples();
    let pixels: Vec<[u8; 3]> = buffer[..info.buffer_size()]
        .chunks_exact(channels)
        .map(|p| [p[0], p[1], p[2]])
        .collect();
    let coloured = pixels
        .iter()
        .filter(|&&p| is_shade_of(p, MeshRole::Object.color()))
        .count();
    let distinct: std::collections::BTreeSet<[u8; 3]> = pixels.iter().copied().collect();
    assert!(
        coloured > 100 && distinct.len() > 50,
        "screenshot: {coloured} object-coloured pixels, {} colours",
        distinct.len()
    );
    driver.call("DELETE", &format!("/session/{sid}"), None);
}
