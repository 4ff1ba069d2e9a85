//! The web app in a real Chromium against a real `velopace serve` on a
//! temporary SQLite database: sign in, a rider (and a refused one, its
//! error beside its field), a real GPX uploaded (picked and dropped), a plan made and drawn, a
//! FIT workout downloaded and decoded, ride mode simulated with its cues
//! spoken at their distances, a batch followed to the end; screenshots in
//! `target/tmp/browser/`.
//!
//! Needs Debian's `chromium` and `chromium-driver` (`.ci/run` installs
//! them); without them it fails saying so, unless `VELOPACE_SKIP_BROWSER`
//! is set to skip it knowingly.

mod webdriver;

use serde_json::{Value, json};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};
use webdriver::{Browser, free_port};

/// `velopace serve` on a fresh database, killed when dropped.
struct Server {
    child: Child,
    url: String,
    key: String,
}

impl Server {
    fn start(dir: &Path) -> Self {
        let port = free_port();
        let mut child = Command::new(env!("CARGO_BIN_EXE_velopace"))
            .args(["serve", "--addr", &format!("127.0.0.1:{port}"), "--workers", "1"])
            .arg("--database")
            .arg(dir.join("velopace.db"))
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
        let key = lines
            .by_ref()
            .map_while(Result::ok)
            .find_map(|line| line.strip_prefix("api key: ").map(str::to_owned))
            .expect("a new database prints its key");
        // The rest of stdout (the bundled courses) is read and dropped.
        std::thread::spawn(move || lines.for_each(drop));
        let url = format!("http://127.0.0.1:{port}");
        let deadline = Instant::now() + Duration::from_secs(30);
        while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
            assert!(Instant::now() < deadline, "velopace serve did not listen");
            std::thread::sleep(Duration::from_millis(50));
        }
        Self { child, url, key }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// The first of `names` on `PATH`, or at `/usr/bin`.
fn program(names: &[&str]) -> Option<PathBuf> {
    let path = std::env::var_os("PATH").unwrap_or_default();
    let dirs: Vec<PathBuf> = std::env::split_paths(&path).chain([PathBuf::from("/usr/bin")]).collect();
    names.iter().flat_map(|n| dirs.iter().map(move |d| d.join(n))).find(|p| p.is_file())
}

/// A GET of the API from the page, with the key it signed in with.
fn api(browser: &Browser, path: &str) -> Value {
    browser.run(
        "return fetch(arguments[0], {headers: {Authorization: 'Bearer ' + localStorage.getItem('velopace.key')}}).then(r => r.json())",
        json!([path]),
    )
}

/// Waits for a file the browser has finished downloading.
fn downloaded(dir: &Path, name: &str) -> Vec<u8> {
    let path = dir.join(name);
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let partial = std::fs::read_dir(dir).unwrap().flatten().any(|e| e.file_name().to_string_lossy().ends_with(".crdownload"));
        if path.is_file() && !partial {
            return std::fs::read(&path).unwrap();
        }
        assert!(Instant::now() < deadline, "{name} was not downloaded");
        std::thread::sleep(Duration::from_millis(100));
    }
}

#[test]
fn a_coach_goes_from_a_gpx_file_to_a_plan_a_fit_file_and_a_ride() {
    let (Some(chromedriver), chromium) = (program(&["chromedriver"]), program(&["chromium", "chromium-browser", "google-chrome"])) else {
        if std::env::var_os("VELOPACE_SKIP_BROWSER").is_some() {
            eprintln!("SKIPPED (VELOPACE_SKIP_BROWSER is set): the browser test of the web app");
            return;
        }
        panic!(
            "the browser test needs Chromium and chromedriver: apt-get install chromium chromium-driver \
             (or set VELOPACE_SKIP_BROWSER=1 to skip it knowingly)"
        );
    };
    let dir = std::env::temp_dir().join(format!("velopace-browser-{}", std::process::id()));
    let downloads = dir.join("downloads");
    let shots = Path::new(env!("CARGO_TARGET_TMPDIR")).join("browser");
    for d in [&dir, &downloads, &shots] {
        std::fs::create_dir_all(d).unwrap();
    }
    let server = Server::start(&dir);
    let browser = Browser::start(&chromedriver, chromium.as_deref(), &downloads);
    let url = &server.url;

    // Sign in: a wrong key is refused beside the field, the right one kept.
    browser.goto(&format!("{url}/"));
    browser.fill("#f-key", "vp_not_a_key");
    browser.click("form button[type=submit]");
    let refused = browser.wait_for("the refused key", "return document.querySelector('#f-key-error').textContent");
    assert_eq!(refused, "the server does not know this key");
    assert_eq!(browser.run("return document.querySelector('#f-key').getAttribute('aria-invalid')", json!([])), "true");
    browser.fill("#f-key", &server.key);
    browser.click("form button[type=submit]");
    browser.wait_for("the plans page", "return document.querySelector('h1').textContent === 'Plans'");

    // A rider: an impossible mass is refused beside its field, then made.
    browser.goto(&format!("{url}/#/riders"));
    browser.fill("#f-name", "Ana");
    browser.fill("#f-mass_kg", "5");
    browser.fill("#f-cda_m2", "0.26");
    browser.click("form button[type=submit]");
    let error = browser.wait_for("the mass error", "return document.querySelector('#f-mass_kg-error').textContent");
    assert!(error.as_str().unwrap().contains("10"), "{error}");
    browser.fill("#f-mass_kg", "76");
    browser.click("form button[type=submit]");
    browser.wait_for(
        "the rider saved",
        "return document.querySelector('h1').textContent === 'Riders' && document.querySelector('tbody a')?.textContent === 'Ana'",
    );

    // A real GPX (a recorded road ride, tests/data) through the file picker.
    browser.goto(&format!("{url}/#/courses"));
    let gpx = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/urbanbiker-2019-04-18-first-400.gpx");
    browser.upload("#f-file", &gpx);
    browser.fill("#f-name", "Urban Biker");
    browser.click("form button[type=submit]");
    browser.wait_for(
        "the course page",
        "return document.querySelector('h1').textContent === 'Urban Biker' && document.querySelectorAll('.route-line').length > 0",
    );
    let course_id = browser.run("return location.hash.split('/')[2]", json!([]));
    let course = api(&browser, &format!("/v1/courses/{}", course_id.as_str().unwrap()));
    assert!((course["summary"]["distance_m"].as_f64().unwrap() - 3147.4).abs() < 1.0, "{}", course["summary"]);

    // The same file dropped on the upload area, as from a file manager.
    browser.goto(&format!("{url}/#/courses"));
    browser.find(".drop");
    let name = browser.run(
        "const file = new File([arguments[0]], 'dropped ride.gpx', {type: 'application/gpx+xml'});
         const data = new DataTransfer();
         data.items.add(file);
         const area = document.querySelector('.drop');
         for (const kind of ['dragover', 'drop']) area.dispatchEvent(new DragEvent(kind, {dataTransfer: data, bubbles: true, cancelable: true}));
         return document.querySelector('#f-name').value",
        json!([std::fs::read_to_string(&gpx).unwrap()]),
    );
    assert_eq!(name, "dropped ride");
    browser.click("form button[type=submit]");
    browser.wait_for("the dropped course", "return document.querySelector('h1').textContent === 'dropped ride'");

    // A plan on the first, drawn.
    browser.goto(&format!("{url}/#/plans/new?course={}", course_id.as_str().unwrap()));
    browser.find("#f-rider_id option");
    browser.fill("#f-mean_power_w", "230");
    browser.fill("#f-wind_speed_mps", "3");
    browser.fill("#f-wind_from_deg", "250");
    // A typo is refused beside its field, not dropped from the request.
    browser.fill("#f-max_power_w", "4OO");
    browser.click("form button[value=plan]");
    let typo = browser.wait_for("the typo refused", "return document.querySelector('#f-max_power_w-error').textContent");
    assert_eq!(typo, "not a number: 4OO");
    browser.fill("#f-max_power_w", "400");
    browser.click("#f-sensitivity");
    browser.click("form button[value=plan]");
    browser.wait_for("the plan page", "return document.querySelector('#predicted-time') !== null");
    let plan_id = browser.run("return location.hash.split('/')[2]", json!([])).as_str().unwrap().to_owned();
    let plan = api(&browser, &format!("/v1/plans/{plan_id}"));
    assert_eq!(plan["solver"]["converged"], true, "{}", plan["solver"]);
    let t = plan["predicted_time_s"].as_f64().unwrap().round() as u64;
    assert_eq!(browser.text("#predicted-time .value"), format!("{}:{:02}", t / 60, t % 60));
    let cues = plan["cues"].as_array().unwrap();
    assert_eq!(browser.run("return document.querySelectorAll('#cues tbody tr').length", json!([])), json!(cues.len()));
    let drawn = browser.run(
        "return ['.panel-elevation path', '.panel-power path', '.cue-steps', '.panel-speed path', '.route-line']
                  .map(s => [s, document.querySelectorAll(s).length])",
        json!([]),
    );
    for pair in drawn.as_array().unwrap() {
        assert!(pair[1].as_u64().unwrap() > 0, "nothing drawn for {}", pair[0]);
    }
    // The cue steps pass through every cue's target: one horizontal run each.
    let steps = browser.run("return document.querySelector('.cue-steps').getAttribute('d').split('V').length - 1", json!([]));
    assert_eq!(steps, json!(cues.len()));
    assert_eq!(browser.run("return document.querySelectorAll('#baselines tbody tr').length", json!([])), json!(3));
    // What moves the time: a row per parameter, the API's derivative in each.
    let parameters = plan["sensitivity"]["parameters"].as_array().expect("asked for with the checkbox");
    assert_eq!(parameters.len(), 6, "wind given: every parameter");
    for p in parameters {
        let per = p["per_percent_s"].as_f64().unwrap();
        let shown = browser.run(
            "return document.querySelector(`#sensitivity tr[data-parameter=${arguments[0]}] .per-percent`).textContent",
            json!([p["parameter"]]),
        );
        let sign = if per > 0.0 {
            "+"
        } else if per < 0.0 {
            "−"
        } else {
            ""
        };
        assert_eq!(shown, json!(format!("{sign}{:.2} s", per.abs())), "{}", p["parameter"]);
    }
    browser.run("document.querySelector('#sensitivity').scrollIntoView()", json!([]));
    browser.screenshot(&shots.join("plan-sensitivity.png"));
    browser.run("window.scrollTo(0, 0)", json!([]));
    browser.screenshot(&shots.join("plan.png"));

    // The FIT workout, downloaded as a user would and decoded independently.
    browser.click("button[data-format=fit-workout]");
    let fit = downloaded(&downloads, &format!("plan-{plan_id}-workout.fit"));
    let records = fitparser::from_bytes(&fit).expect("a FIT file fitparser reads");
    let steps: Vec<_> = records.iter().filter(|r| r.kind() == fitparser::profile::MesgNum::WorkoutStep).collect();
    assert_eq!(steps.len(), cues.len());
    let value = |r: &fitparser::FitDataRecord, name: &str| r.fields().iter().find(|f| f.name() == name).unwrap().value().clone();
    for (step, cue) in steps.iter().zip(cues) {
        let target = cue["target_w"].as_f64().unwrap() as i64;
        assert_eq!(value(step, "custom_target_power_high"), fitparser::Value::SInt64(1000 + target + 5));
        let fitparser::Value::Float64(d) = value(step, "duration_distance") else { panic!("a distance step") };
        assert!((d - (cue["end_m"].as_f64().unwrap() - cue["start_m"].as_f64().unwrap())).abs() <= 0.005);
    }
    // ZWO needs the FTP: asked for without one, the error is beside the field.
    browser.click("button[data-format=zwo]");
    let ftp = browser.wait_for("the FTP error", "return document.querySelector('#f-ftp_w-error').textContent");
    assert!(ftp.as_str().unwrap().contains("ftp"), "{ftp}");

    // Ride mode, simulated at 20× the plan's speeds: every cue spoken, in
    // order, once its announce point is reached and within one tick of it.
    browser.resize(412, 915);
    browser.click("a[href$='/ride']");
    browser.select("#f-sim_speed", "20");
    browser.click("#ride-simulate");
    let mut seen = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let state = browser.run(
            "return [document.querySelector('#ride-target').dataset.cue, document.querySelector('#ride-distance .value').textContent,
                     document.querySelector('#ride-cue').textContent]",
            json!([]),
        );
        if let (Some(cue), Some(km)) = (state[0].as_str(), state[1].as_str()) {
            let (cue, m): (usize, f64) = (cue.parse().unwrap(), km.trim_end_matches(" km").parse::<f64>().unwrap() * 1000.0);
            // The target shown is the cue of the stretch the rider is on.
            assert!(
                cues[cue]["start_m"].as_f64().unwrap() <= m + 10.0 && m <= cues[cue]["end_m"].as_f64().unwrap() + 10.0,
                "cue {cue} at {m} m"
            );
            seen.push(cue);
        }
        if state[2].as_str().unwrap_or_default().starts_with("Finished") {
            break;
        }
        assert!(Instant::now() < deadline, "the simulated ride did not finish");
        std::thread::sleep(Duration::from_millis(150));
    }
    assert!(seen.windows(2).all(|w| w[0] <= w[1]) && seen.len() > 3, "{seen:?}");
    let spoken = browser.run("return window.velopaceSpoken", json!([]));
    let spoken = spoken.as_array().unwrap();
    assert_eq!(spoken.len(), cues.len(), "every cue spoken once");
    let fastest = plan["profile"]["speed_mps"].as_array().unwrap().iter().filter_map(Value::as_f64).fold(0.0, f64::max);
    for (k, (said, cue)) in spoken.iter().zip(cues).enumerate() {
        assert_eq!(said["cue"], json!(k));
        assert_eq!(said["text"], cue["text"]);
        let (at, announce) = (said["spoken_at_m"].as_f64().unwrap(), cue["announce_at_m"].as_f64().unwrap());
        // A tick is 0.1 s of the page's clock; allow timers three times late.
        assert!(
            at >= announce - 1e-6 && at - announce <= fastest * 20.0 * 0.3 + 1.0,
            "cue {k} announced at {announce} m, spoken at {at} m"
        );
    }
    assert_eq!(browser.run("return document.querySelectorAll('#spoken li').length", json!([])), json!(cues.len()));
    browser.screenshot(&shots.join("ride-phone.png"));

    // The plan on a phone-sized screen: nothing wider than the screen.
    browser.goto(&format!("{url}/#/plans/{plan_id}"));
    browser.find("#predicted-time");
    let overflow = browser.run("return document.documentElement.scrollWidth - document.documentElement.clientWidth", json!([]));
    assert!(overflow.as_i64().unwrap() <= 0, "the page is {overflow} px wider than a phone");
    browser.screenshot(&shots.join("plan-phone.png"));
    browser.resize(1280, 1600);

    // A batch of three mean powers, followed to the end.
    browser.goto(&format!("{url}/#/plans/new?course={}", course_id.as_str().unwrap()));
    browser.find("#f-rider_id option");
    // Enter in the batch field makes the batch.
    browser.fill("#f-batch_means", "210, 230, 250\u{E007}");
    browser.wait_for(
        "the batch to finish",
        "return document.querySelector('label[for=batch-progress]')?.textContent.startsWith('3 of 3 items finished (3 planned')",
    );
    let links = browser.run("return [...document.querySelectorAll('#batch-items tbody a')].map(a => a.textContent)", json!([]));
    assert_eq!(links, json!(["the 210 W plan", "the 230 W plan", "the 250 W plan"]));
    // A batch item the API refuses points at the form's own field.
    browser.goto(&format!("{url}/#/plans/new?course={}", course_id.as_str().unwrap()));
    browser.find("#f-rider_id option");
    browser.fill("#f-batch_means", "230, -5");
    browser.click("form button[value=batch]");
    let refused = browser.wait_for("the refused batch", "return document.querySelector('#f-batch_means-error').textContent");
    assert!(refused.as_str().unwrap().contains("-5"), "{refused}");
    browser.screenshot(&shots.join("refused.png"));
}
