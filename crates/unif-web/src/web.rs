//! The browser entry point: starts eframe on the page's canvas and reports
//! a failure to start in the page itself.

use wasm_bindgen::JsCast;
use wasm_bindgen::prelude::*;

use crate::status::{Status, write_element};

/// Id of the canvas in `static/index.html`.
const CANVAS_ID: &str = "unif_canvas";

fn fail(message: String) {
    log::error!("{message}");
    write_element("path", &format!("The demo could not start: {message}"));
    let status = Status {
        phase: "error".into(),
        error: Some(message),
        ..Status::default()
    };
    write_element("status", &status.to_json());
}

/// Called by the wasm-bindgen glue when the module is instantiated.
#[wasm_bindgen(start)]
pub fn start() {
    console_error_panic_hook::set_once();
    wasm_bindgen_futures::spawn_local(async {
        let Some(canvas) = web_sys::window()
            .and_then(|w| w.document())
            .and_then(|d| d.get_element_by_id(CANVAS_ID))
            .and_then(|e| e.dyn_into::<web_sys::HtmlCanvasElement>().ok())
        else {
            fail(format!("no <canvas id=\"{CANVAS_ID}\"> on the page"));
            return;
        };
        let query = web_sys::window()
            .and_then(|w| w.location().search().ok())
            .unwrap_or_default();
        let (options, mut notes) = crate::app::PageOptions::parse(&query);
        if !query.is_empty() {
            notes.insert(0, format!("URL options {query}: {options:?}"));
        }
        let runner = eframe::WebRunner::new();
        let started = runner
            .start(
                canvas,
                eframe::WebOptions::default(),
                Box::new(move |cc| {
                    crate::WebApp::from_creation_context(cc, options, notes)
                        .map(|app| Box::new(app) as Box<dyn eframe::App>)
                        .map_err(|e| e.into())
                }),
            )
            .await;
        if let Err(e) = started {
            fail(format!("{e:?}"));
        }
    });
}
