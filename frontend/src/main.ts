import "./styles.css";
import { loadConfig } from "./api/config";
import { TokenStore } from "./api/token";
import { App } from "./shell/app";

const tokens = new TokenStore(window.localStorage);
const cleaned = tokens.adoptFromUrl(location.href);
if (cleaned !== null) history.replaceState(null, "", cleaned);

const root = document.getElementById("app")!;
void loadConfig().then((config) => new App(root, tokens, config).start());
