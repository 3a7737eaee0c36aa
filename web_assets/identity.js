// eagle_tuner's browser-side identity (app/drafts.py): an id for this browser tab that survives a
// reload (sessionStorage is per tab), and the author and lab group this browser last saved with
// (localStorage). Sent once per page load to a hidden text control, whose id the server passes;
// the server restores the tab's unsaved tuning kept under that id and prefills Save as.
((uuid) => {
  const key = "eagle_tuner.tab";
  let id = null;
  try {
    id = sessionStorage.getItem(key);
    if (!id) {
      id = (crypto.randomUUID && crypto.randomUUID()) || String(Math.random()).slice(2) + Date.now();
      sessionStorage.setItem(key, id);
    }
  } catch (e) { id = null; } // storage refused (privacy mode): no draft is kept for this tab
  let author = "", group = "";
  try {
    author = localStorage.getItem("eagle_tuner.author") || "";
    group = localStorage.getItem("eagle_tuner.group") || "";
  } catch (e) { /* nothing remembered */ }
  const send = (tries) => {
    const m = window.__viserMutable;
    if (m && typeof m.sendMessage === "function") {
      m.sendMessage({ type: "GuiUpdateMessage", uuid, updates: { value: JSON.stringify({ id, author, group }) } });
    } else if (tries > 0) {
      setTimeout(() => send(tries - 1), 100);
    }
  };
  send(100);
})
